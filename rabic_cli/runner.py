"""The in-process, deterministic scenario runner: controller and emulator in one loop."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller_service.base import Controller, make_controller
from controller_service.params import ControllerParams, RabicParams, load_params, load_shipped
from rabic_cli.backends import make_backend
from rabic_cli.mcap_log import write_run_mcap
from rabic_cli.metrics import compute_metrics
from rabic_cli.plots import write_plots
from rabic_cli.runlog import SCENE_DECIMATION, RunLog
from rabic_cli.scenarios import Scenario
from rabic_contract.robot import RobotBackend, RobotMeta
from robot_emulator.mujoco_robot import MujocoRobot


@dataclass(frozen=True, slots=True)
class RunOptions:
    """How to run a scenario.

    Attributes:
        no_obstacle: remove the obstacle (free-space run).
        params_file: controller parameters to use instead of the scenario's shipped set.
        duration_s: override the scenario's run length.
        write_outputs: write plots and the MCAP log (metrics.json is always written).
    """

    no_obstacle: bool = False
    params_file: str | None = None
    duration_s: float | None = None
    write_outputs: bool = True


def scenario_params(scenario: Scenario, opts: RunOptions) -> ControllerParams:
    """The controller parameters of a run."""
    return load_params(opts.params_file) if opts.params_file else load_shipped(scenario.params)


def initial_state(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """q(0) = θd(0), q̇(0) = θ̇d(0) (RABIC_NOTES.md: starting from rest kicks ~25 Nm)."""
    ev = scenario.trajectory().evaluator()
    ev.evaluate(0.0)
    return ev.q.copy(), ev.dq.copy()


def run_loop(backend: MujocoRobot | RobotBackend, ctrl: Controller, steps: int, log: RunLog) -> float:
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


def run_inprocess(
    scenario: Scenario, out_dir: Path | None, opts: RunOptions = RunOptions()
) -> dict[str, Any]:
    """Run one scenario in-process; write ``out_dir/NAME/`` if given; return metrics."""
    params = scenario_params(scenario, opts)
    backend = make_backend(scenario.model, scenario.name, scenario.box_mass_kg, opts.no_obstacle)
    try:
        meta = backend.meta
        if params.dof != meta.dof:
            raise ValueError(f"parameters have {params.dof} joints, the robot {meta.dof}")
        q0, dq0 = initial_state(scenario)
        backend.reset(q0, dq0)
        ctrl = make_controller(params, scenario.trajectory(), meta.period_s)
        duration = opts.duration_s if opts.duration_s is not None else scenario.duration_s
        steps = round(duration / meta.period_s)
        n_terms = params.n_terms if isinstance(params, RabicParams) else 1
        log = RunLog(steps=steps, dof=meta.dof, n_terms=n_terms)
        wall = run_loop(backend, ctrl, steps, log)
        extra: dict[str, Any] = getattr(backend, "describe", dict)()
    finally:
        backend.close()
    title = f"{scenario.name} ({ctrl.kind.upper()})"
    return finish_run(
        scenario, params.name, opts, "inprocess", wall, duration, meta, extra, log, out_dir, title
    )


def finish_run(
    scenario: Scenario,
    params_name: str,
    opts: RunOptions,
    transport: str,
    wall_s: float,
    duration_s: float,
    meta: RobotMeta,
    extra: dict[str, Any],
    log: RunLog,
    out_dir: Path | None,
    title: str,
) -> dict[str, Any]:
    """Metrics of a finished run (either transport); writes ``out_dir/NAME/`` if given."""
    metrics: dict[str, Any] = {
        "scenario": scenario.name,
        "robot": scenario.model,
        "controller": scenario.controller,
        "params": params_name,
        "box_mass_kg": None if opts.no_obstacle else scenario.box_mass_kg,
        "no_obstacle": opts.no_obstacle,
        "transport": transport,
        "wall_s": round(wall_s, 4),
        "realtime_factor": round(duration_s / wall_s, 2) if wall_s > 0 else None,
        "joint_names": list(meta.joint_names),
        "gravity_compensated": meta.gravity_compensated,
        **extra,
    }
    metrics.update(compute_metrics(log, meta.period_s))
    if out_dir is not None:
        run_dir = out_dir / (scenario.name + ("-free" if opts.no_obstacle else ""))
        run_dir.mkdir(parents=True, exist_ok=True)
        if opts.write_outputs:
            write_plots(log, list(meta.joint_names), title, run_dir)
            metrics["mcap_messages"] = write_run_mcap(log, run_dir / "log.mcap")
        (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics
