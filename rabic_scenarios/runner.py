"""The in-process, deterministic scenario runner: controller and emulator in one loop."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any

from controller_service.base import Controller, make_controller
from controller_service.params import ControllerParams, RabicParams, load_params, load_shipped
from rabic_contract.robot import RobotBackend, RobotMeta
from rabic_scenarios.catalog import Scenario, initial_state
from rabic_scenarios.factories import default_scene, make_backend
from rabic_scenarios.mcap_log import RunChannels, write_run_mcap
from rabic_scenarios.metrics import compute_metrics
from rabic_scenarios.overrides import SceneParams, apply_params, apply_scene, config_hash
from rabic_scenarios.plots import write_plots
from rabic_scenarios.runlog import SCENE_DECIMATION, RunLog
from robot_emulator.scenes import FR3SceneParams


@dataclass(frozen=True, slots=True)
class RunOptions:
    """How to run a scenario.

    Attributes:
        no_obstacle: remove the obstacle (free-space run).
        params_file: controller parameters to use instead of the scenario's shipped set.
        duration_s: override the scenario's run length.
        write_outputs: write plots and the MCAP log (metrics.json is always written).
        scene: scene overrides, ``{field: value}`` or ``{field*: factor}``
            (:func:`~rabic_scenarios.overrides.apply_scene`), applied after the scenario's box mass.
        params: controller-parameter overrides, nested keys dotted (``impedance.Br``)
            (:func:`~rabic_scenarios.overrides.apply_params`).
        mcap_extra: extra channels of the MCAP log (the Foxglove ones, from the CLI).
    """

    no_obstacle: bool = False
    params_file: str | None = None
    duration_s: float | None = None
    write_outputs: bool = True
    scene: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    mcap_extra: tuple[RunChannels, ...] = ()


def scenario_params(scenario: Scenario, opts: RunOptions) -> ControllerParams:
    """The controller parameters of a run (the overrides applied)."""
    base = load_params(opts.params_file) if opts.params_file else load_shipped(scenario.params)
    return apply_params(base, opts.params)


def scenario_scene(scenario: Scenario, opts: RunOptions) -> SceneParams:
    """The scene parameters of a run: the model's scene, the scenario's box, the overrides."""
    return apply_scene(
        scenario.model, default_scene(scenario.model, scenario.box_mass_kg, opts.no_obstacle), opts.scene
    )


def run_duration_s(scenario: Scenario, opts: RunOptions) -> float:
    """Simulated length of a run [s]."""
    return opts.duration_s if opts.duration_s is not None else scenario.duration_s


def box_mass_of(scene: SceneParams) -> float:
    """Mass of the pushed box of a scene [kg]."""
    return scene.box_mass_kg if isinstance(scene, FR3SceneParams) else scene.red_box_mass_kg


def run_config_hash(scenario: Scenario, opts: RunOptions) -> str:
    """:func:`~rabic_scenarios.overrides.config_hash` of a run (no MuJoCo needed)."""
    return config_hash(
        scenario.name,
        scenario_scene(scenario, opts),
        scenario_params(scenario, opts),
        run_duration_s(scenario, opts),
        opts.no_obstacle,
    )


def run_loop(backend: RobotBackend, ctrl: Controller, steps: int, log: RunLog) -> float:
    """The closed loop: state k → command k → step. Returns the loop's wall time [s]."""
    state = backend.state()
    ctrl.reset(state.time_s, state.q_rad, state.dq_rad_per_s, state.tau_cmd_Nm, align_reference=False)
    log.attach(state, ctrl)  # one slice assignment per block of buffers and tick
    record_state, record_controller = log.record_state, log.record_controller
    compute, step, observe, scene = ctrl.compute, backend.step, backend.scene_observation, log.scene
    t0 = time.perf_counter()
    for k in range(steps):
        record_state(k, state)
        if k % SCENE_DECIMATION == 0:
            scene.append(observe())
        tau = compute(state.time_s, state.q_rad, state.dq_rad_per_s, state.tau_ext_Nm)
        record_controller(k, ctrl)
        state = step(tau)
    wall = time.perf_counter() - t0
    log.check_attached()
    return wall


@dataclass(frozen=True, slots=True)
class FinishedRun:
    """A run that has ended, on either transport, ready for its metrics and outputs.

    Attributes:
        scenario: what ran.
        params_name: the controller parameter set.
        opts: how it ran.
        transport: ``"inprocess"`` or ``"zenoh"``.
        wall_s: wall time of the closed loop [s].
        duration_s: simulated time [s].
        meta: the robot's meta.
        robot_description: the backend's :meth:`~rabic_contract.robot.RobotBackend.describe`.
        log: the per-step log.
        title: the plots' title.
    """

    scenario: Scenario
    params_name: str
    opts: RunOptions
    transport: str
    wall_s: float
    duration_s: float
    meta: RobotMeta
    robot_description: dict[str, Any]
    log: RunLog
    title: str


def run_inprocess(
    scenario: Scenario,
    out_dir: Path | None,
    opts: RunOptions = RunOptions(),
    *,
    run_dir: Path | None = None,
) -> dict[str, Any]:
    """Run one scenario in-process; write ``out_dir/NAME/`` (or ``run_dir``) if given; return
    metrics."""
    params = scenario_params(scenario, opts)
    backend = make_backend(
        scenario.model,
        scenario.name,
        scenario.box_mass_kg,
        opts.no_obstacle,
        scene_params=scenario_scene(scenario, opts),
    )
    try:
        meta = backend.meta
        if params.dof != meta.dof:
            raise ValueError(f"parameters have {params.dof} joints, the robot {meta.dof}")
        q0, dq0 = initial_state(scenario)
        backend.reset(q0, dq0)
        ctrl = make_controller(params, scenario.trajectory(), meta.period_s)
        duration = run_duration_s(scenario, opts)
        steps = round(duration / meta.period_s)
        n_terms = params.n_terms if isinstance(params, RabicParams) else 1
        log = RunLog(steps=steps, dof=meta.dof, n_terms=n_terms)
        wall = run_loop(backend, ctrl, steps, log)
        description = backend.describe()
    finally:
        backend.close()
    run = FinishedRun(
        scenario=scenario,
        params_name=params.name,
        opts=opts,
        transport="inprocess",
        wall_s=wall,
        duration_s=duration,
        meta=meta,
        robot_description=description,
        log=log,
        title=f"{scenario.name} ({ctrl.kind.upper()})",
    )
    return finish_run(run, out_dir, run_dir=run_dir)


def finish_run(run: FinishedRun, out_dir: Path | None, *, run_dir: Path | None = None) -> dict[str, Any]:
    """Metrics of a finished run (either transport); writes ``out_dir/NAME/`` (or ``run_dir``)
    if given."""
    scenario, opts, meta, log = run.scenario, run.opts, run.meta, run.log
    metrics: dict[str, Any] = {
        "scenario": scenario.name,
        "robot": scenario.model,
        "controller": scenario.controller,
        "params": run.params_name,
        "box_mass_kg": None if opts.no_obstacle else box_mass_of(scenario_scene(scenario, opts)),
        "no_obstacle": opts.no_obstacle,
        "transport": run.transport,
        "wall_s": round(run.wall_s, 4),
        "realtime_factor": round(run.duration_s / run.wall_s, 2) if run.wall_s > 0 else None,
        "joint_names": list(meta.joint_names),
        "gravity_compensated": meta.gravity_compensated,
        # the metrics are deterministic for one MuJoCo (and numpy) build only
        "versions": {name: version(name) for name in ("mujoco", "numpy")},
        **run.robot_description,
        "overrides": {"scene": dict(opts.scene), "params": dict(opts.params)},
        "config_hash": run_config_hash(scenario, opts),
    }
    metrics.update(compute_metrics(log, meta.period_s, meta.tau_max_Nm))
    if run_dir is None and out_dir is not None:
        run_dir = out_dir / (scenario.name + ("-free" if opts.no_obstacle else ""))
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        if opts.write_outputs:
            write_plots(log, list(meta.joint_names), run.title, run_dir)
            metrics["mcap_messages"] = write_run_mcap(
                log, run_dir / "log.mcap", meta, scenario.controller, opts.mcap_extra
            )
        # written last and renamed into place: a metrics.json is always a finished run's
        tmp = run_dir / "metrics.json.tmp"
        tmp.write_text(json.dumps(metrics, indent=2) + "\n")
        tmp.replace(run_dir / "metrics.json")
    return metrics
