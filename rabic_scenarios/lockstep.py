"""A scenario over Zenoh: emulator and controller as separate processes in lock-step
(`rabic scenario run NAME --transport zenoh`); the logs of both sides are merged into the
same outputs as the in-process run, to the last bit."""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller_service.params import RabicParams
from rabic_contract.errors import ParameterError
from rabic_contract.messages import StateMsg
from rabic_contract.proc import Child, free_port, rabic_argv, stop_all
from rabic_contract.robot import RobotState
from rabic_scenarios.catalog import Scenario
from rabic_scenarios.runlog import SCENE_DECIMATION, RunLog
from rabic_scenarios.runner import FinishedRun, RunOptions, finish_run, scenario_params

CONTROLLER_FIELDS = (
    "tau_cmd",
    "theta_d",
    "theta_r",
    "ctrl_limited",
    "xi1",
    "xi2",
    "z",
    "psi_hat",
    "phi_hat",
)
ROBOT_FIELDS = (
    "t_s",
    "q",
    "dq",
    "tau_applied",
    "tau_measured",
    "tau_ext",
    "contact_force",
    "torque_limited",
)


@dataclass(frozen=True, slots=True)
class SideLaunch:
    """How to start one side (emulator or controller) of a lock-step pair.

    Attributes:
        prefix: words put before the command, e.g. ``("ip", "netns", "exec", "robot-ns")``
            to run this side in another network namespace.
        zenoh_argv: zenoh options of this side (e.g. ``("--config", "robot.json5",
            "--connect", "tls/10.0.0.1:7447")``), replacing the shared ones (a private hub,
            plus the ``--config/--connect/--cfg`` given to the run); ``None``: the shared ones.
    """

    prefix: tuple[str, ...] = ()
    zenoh_argv: tuple[str, ...] | None = None

    def argv(self, command: list[str], shared_zenoh_argv: list[str]) -> list[str]:
        """The full command line of this side."""
        zargs = shared_zenoh_argv if self.zenoh_argv is None else list(self.zenoh_argv)
        return [*self.prefix, *command, *zargs]


def run_lockstep_pair(
    scenario: Scenario,
    steps: int,
    workdir: Path,
    opts: RunOptions,
    zenoh_argv: tuple[str, ...] = (),
    timeout_s: float = 600.0,
    *,
    emulator: SideLaunch = SideLaunch(),
    controller: SideLaunch = SideLaunch(),
) -> tuple[Path, Path, float]:
    """Run emulator and controller processes in lock-step for ``steps`` commands.

    ``emulator`` and ``controller`` say how to start each side (default: locally, meeting at
    a private loopback hub); ``zenoh_argv``: zenoh options for both (``--config``,
    ``--connect``, ``--cfg``), after the private hub.

    Returns the two log files and the wall time of the exchange [s].
    """
    hub = f"tcp/127.0.0.1:{free_port()}"
    zargs = ["--hub", hub, *zenoh_argv]
    robot_log = workdir / "robot.npz"
    ctrl_log = workdir / "controller.npz"
    emu_cmd = rabic_argv(
        "emulator",
        "--model",
        scenario.model,
        "--scenario",
        scenario.name,
        "--lockstep",
        "--steps",
        str(steps),
        "--log",
        str(robot_log),
        "--no-rt",  # no deadline: as fast as possible, at normal priority
    )
    ctl_cmd = rabic_argv(
        "controller",
        "--robot",
        scenario.model,
        "--controller",
        scenario.controller,
        "--scenario",
        scenario.name,
        "--steps",
        str(steps),
        "--log",
        str(ctrl_log),
        "--scenario-start",
        "--no-rt",
    )
    if opts.no_obstacle:
        emu_cmd.append("--no-obstacle")
    if opts.params_file:
        ctl_cmd += ["--params", opts.params_file]
    t0 = time.perf_counter()
    emu = Child("emulator", emulator.argv(emu_cmd, zargs)).start()
    ctl = Child("controller", controller.argv(ctl_cmd, zargs))
    try:
        ctl.start()
        rc_ctl = ctl.wait(timeout_s)
        rc_emu = emu.wait(30.0)
    finally:
        stop_all([emu, ctl])
    wall = time.perf_counter() - t0
    if rc_ctl != 0 or rc_emu != 0:
        raise RuntimeError(f"lock-step run failed: controller exit {rc_ctl}, emulator exit {rc_emu}")
    return robot_log, ctrl_log, wall


class RobotSideLog:
    """The robot side of a lock-step log: states 0..steps-1 and the scene every
    :data:`~rabic_scenarios.runlog.SCENE_DECIMATION` ticks (the emulator's ``--log``; a
    :data:`robot_runtime.loop.TickHook`)."""

    def __init__(self, backend: Any, steps: int, dof: int) -> None:
        self.backend = backend
        self.log = RunLog(steps=steps, dof=dof, n_terms=1)
        self.wall_ns = np.zeros(steps, dtype=np.int64)  # when each state was about to go out

    def __call__(self, seq: int, state: RobotState) -> None:
        if seq < self.log.steps:
            self.wall_ns[seq] = time.monotonic_ns()
            self.log.record_state(seq, state)
            if seq % SCENE_DECIMATION == 0:
                self.log.scene.append(self.backend.scene_observation())

    def save(self, path: str | Path) -> None:
        """Write :data:`ROBOT_FIELDS` and the scene observations (JSON) to an .npz file."""
        arrays: dict[str, Any] = {name: getattr(self.log, name) for name in ROBOT_FIELDS}
        arrays["scene"] = np.array(json.dumps(self.log.scene, default=_jsonable))
        arrays["wall_ns"] = self.wall_ns  # CLOCK_MONOTONIC [ns]: the exchange's pace
        np.savez(path, **arrays)


class ControllerSideLog:
    """The controller side of a lock-step log: the controller's signals at every state
    0..steps-1 (the controller's ``--log``; a :data:`controller_service.node.StateHook`)."""

    def __init__(self, steps: int, dof: int, n_terms: int) -> None:
        self.log = RunLog(steps=steps, dof=dof, n_terms=n_terms)

    def __call__(self, msg: StateMsg, ctrl: Any) -> None:
        k = msg.state.tick
        if k < self.log.steps:
            self.log.record_controller(k, ctrl)

    def save(self, path: str | Path) -> None:
        """Write :data:`CONTROLLER_FIELDS` to an .npz file."""
        np.savez(path, **{name: getattr(self.log, name) for name in CONTROLLER_FIELDS})


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


def merge_logs(robot_log: Path, ctrl_log: Path, steps: int, dof: int, n_terms: int) -> RunLog:
    """One :class:`RunLog` from the two sides' logs (:class:`RobotSideLog`,
    :class:`ControllerSideLog`)."""
    log = RunLog(steps=steps, dof=dof, n_terms=n_terms)
    with np.load(robot_log) as r:
        for name in ROBOT_FIELDS:
            getattr(log, name)[:] = r[name]
        log.scene = json.loads(str(r["scene"]))
    with np.load(ctrl_log) as c:
        for name in CONTROLLER_FIELDS:
            getattr(log, name)[:] = c[name]
    return log


def run_over_zenoh(
    scenario: Scenario,
    out_dir: Path | None,
    opts: RunOptions,
    zenoh_argv: tuple[str, ...] = (),
    *,
    emulator: SideLaunch = SideLaunch(),
    controller: SideLaunch = SideLaunch(),
    timeout_s: float = 600.0,
) -> dict[str, Any]:
    """The lock-step counterpart of :func:`rabic_scenarios.runner.run_inprocess`.

    ``zenoh_argv``, ``emulator``, ``controller`` and ``timeout_s`` as in
    :func:`run_lockstep_pair`.
    """
    from rabic_scenarios.factories import make_backend

    if opts.scene or opts.params:
        # the emulator and controller processes take their scene and gains from their own
        # command lines, which carry no overrides
        raise ParameterError("--set", "is given with --transport zenoh", "--transport inprocess")
    params = scenario_params(scenario, opts)
    probe = make_backend(scenario.model, scenario.name, scenario.box_mass_kg, opts.no_obstacle)
    meta = probe.meta
    description = probe.describe()
    probe.close()
    duration = opts.duration_s if opts.duration_s is not None else scenario.duration_s
    steps = round(duration / meta.period_s)
    n_terms = params.n_terms if isinstance(params, RabicParams) else 1
    with tempfile.TemporaryDirectory(prefix="rabic-lockstep-") as tmp:
        robot_log, ctrl_log, wall = run_lockstep_pair(
            scenario, steps, Path(tmp), opts, zenoh_argv, timeout_s, emulator=emulator, controller=controller
        )
        log = merge_logs(robot_log, ctrl_log, steps, meta.dof, n_terms)
    run = FinishedRun(
        scenario=scenario,
        params_name=params.name,
        opts=opts,
        transport="zenoh",
        wall_s=wall,
        duration_s=duration,
        meta=meta,
        robot_description=description,
        log=log,
        title=f"{scenario.name} (zenoh)",
    )
    return finish_run(run, out_dir)
