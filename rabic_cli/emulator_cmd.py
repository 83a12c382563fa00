"""`rabic emulator`: a MuJoCo robot behind the Zenoh robot interface."""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rabic_contract.proc import run_until_signal
from rabic_contract.robot import RobotState
from rabic_contract.zenoh_config import ZenohOptions, open_session
from rabic_scenarios.catalog import initial_state, scenario_for
from rabic_scenarios.factories import make_backend
from rabic_scenarios.runlog import SCENE_DECIMATION
from robot_runtime.endpoint import RobotEndpoint
from robot_runtime.lease import CommandLease
from robot_runtime.loop import LoopConfig, RobotLoop

log = logging.getLogger("rabic.emulator")


@dataclass(frozen=True)
class EmulatorRunConfig:
    """What `rabic emulator` was asked to do.

    Attributes:
        log_file: lock-step runs: save every state and scene observation here (.npz).
        stats_file: save every round-trip and jitter sample plus the final health (.npz).
    """

    model: str
    robot_id: str | None = None
    scenario: str | None = None
    no_obstacle: bool = False
    realtime: bool = True
    steps: int | None = None
    zenoh: ZenohOptions = field(default_factory=lambda: ZenohOptions(hub=True))
    log_file: str | None = None
    stats_file: str | None = None
    arm_gravity_compensation: bool = True
    rt: bool = False
    cpus: frozenset[int] = frozenset()
    miss_limit: int = 20


class StateRecorder:
    """Keeps states 0..steps-1 and scene observations every 10 ticks (lock-step logs)."""

    def __init__(self, backend: Any, steps: int, dof: int) -> None:
        self.backend = backend
        self.rows: dict[str, np.ndarray] = {
            name: np.zeros((steps, dof)) for name in ("q", "dq", "tau_applied", "tau_measured", "tau_ext")
        }
        self.rows["t_s"] = np.zeros(steps)
        self.rows["contact_force"] = np.zeros(steps)
        self.rows["torque_limited"] = np.zeros(steps, dtype=bool)
        self.scene: list[dict[str, Any]] = []
        self.steps = steps

    def __call__(self, seq: int, state: RobotState) -> None:
        k = seq
        if k >= self.steps:
            return
        r = self.rows
        r["t_s"][k] = state.time_s
        r["q"][k] = state.q_rad
        r["dq"][k] = state.dq_rad_per_s
        r["tau_applied"][k] = state.tau_cmd_Nm
        r["tau_measured"][k] = state.tau_measured_Nm
        r["tau_ext"][k] = state.tau_ext_Nm
        r["contact_force"][k] = state.contact_force_N
        r["torque_limited"][k] = state.torque_limited
        if k % SCENE_DECIMATION == 0:
            self.scene.append(self.backend.scene_observation())

    def save(self, path: str) -> None:
        """Write the rows and the scene observations (JSON) to an .npz file."""
        arrays: dict[str, Any] = dict(self.rows)
        arrays["scene"] = np.array(json.dumps(self.scene, default=_jsonable))
        np.savez(path, **arrays)


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


def _restart(backend: Any, q0: np.ndarray, dq0: np.ndarray) -> None:
    backend.reset(q0, dq0)


def run(cfg: EmulatorRunConfig) -> int:
    """Serve the emulated robot until a signal (or ``steps`` commands in lock-step)."""
    scenario = scenario_for(cfg.model, cfg.scenario)
    backend = make_backend(
        cfg.model,
        scenario.name,
        scenario.box_mass_kg,
        cfg.no_obstacle,
        robot_id=cfg.robot_id,
        arm_gravity_compensation=cfg.arm_gravity_compensation,
    )
    q0, dq0 = initial_state(scenario)
    backend.reset(q0, dq0)
    meta = backend.meta
    recorder = None
    if cfg.log_file and cfg.steps:
        recorder = StateRecorder(backend, cfg.steps, meta.dof)
    try:
        with open_session(cfg.zenoh) as session:
            endpoint = RobotEndpoint(session, meta, CommandLease(), miss_limit=cfg.miss_limit)
            if cfg.stats_file:
                endpoint.monitor.keep_all_samples(max(cfg.steps or 0, 600_000))
            loop = RobotLoop(
                backend,
                endpoint,
                LoopConfig(realtime=cfg.realtime, steps=cfg.steps, rt=cfg.rt, rt_cpus=cfg.cpus),
                on_restart=lambda: _restart(backend, q0, dq0),
                on_tick=recorder,
            )
            listen = (
                ", ".join(cfg.zenoh.default_listen()) if not cfg.zenoh.config_file else cfg.zenoh.config_file
            )
            log.info(
                "emulator %s: robot %r, scene %s (%d joints), %s, zenoh %s",
                meta.model,
                meta.robot_id,
                meta.scene,
                meta.dof,
                "real time 1 kHz" if cfg.realtime else "lock-step",
                listen,
            )
            try:
                run_until_signal(loop.run, loop.stop, name="robot-loop")
            finally:
                health = endpoint.health(backend.state().tick, loop.mode)
                endpoint.publish_health(health)
                endpoint.close()
            log.info(
                "emulator stopped: %d cycles, %d misses, %d stale, %d rejected, "
                "max consecutive misses %d, min success rate %.2f, rtt p50 %.0f µs p99 %.0f µs, "
                "reflex trips %d, last state seq %d",
                health.cycles,
                health.misses,
                health.stale,
                sum(health.rejected.values()),
                health.consecutive_misses_max,
                health.success_rate_min,
                health.rtt_us.p50_us,
                health.rtt_us.p99_us,
                endpoint.monitor.reflex_trips,
                endpoint.last_state_seq,
            )
            if cfg.stats_file:
                mon = endpoint.monitor
                assert mon.rtt_log is not None and mon.jitter_log is not None
                np.savez(
                    cfg.stats_file,
                    rtt_us=np.array(mon.rtt_log.samples()),
                    jitter_us=np.array(mon.jitter_log.samples()),
                    counters=np.array(
                        json.dumps(
                            {
                                "cycles": health.cycles,
                                "misses": health.misses,
                                "stale": health.stale,
                                "rejected": health.rejected,
                                "consecutive_misses_max": health.consecutive_misses_max,
                                "success_rate_min": health.success_rate_min,
                                "reflex_trips": mon.reflex_trips,
                            }
                        )
                    ),
                )
    finally:
        if recorder is not None and cfg.log_file:
            recorder.save(cfg.log_file)
        backend.close()
    return 0
