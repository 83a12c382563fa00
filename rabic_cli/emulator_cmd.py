"""`rabic emulator`: a MuJoCo robot behind the Zenoh robot interface."""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rabic_cli.bench.results import save_stats
from rabic_contract.messages import CONSECUTIVE_MISS_LIMIT
from rabic_contract.proc import run_until_signal
from rabic_contract.rt import RealtimeConfig, add_rt_arguments, rt_from_args
from rabic_contract.zenoh_config import ZenohOptions, add_zenoh_arguments, open_session, options_from_args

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
    rt: RealtimeConfig = field(default_factory=RealtimeConfig)
    miss_limit: int = CONSECUTIVE_MISS_LIMIT


def _restart(backend: Any, q0: np.ndarray, dq0: np.ndarray) -> None:
    backend.reset(q0, dq0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic emulator`."""
    parser.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    parser.add_argument("--robot", help="robot id in the key expressions (default: the model name)")
    parser.add_argument("--scenario", help="scene and initial state of this scenario")
    parser.add_argument("--no-obstacle", action="store_true")
    parser.add_argument(
        "--no-arm-gravity-compensation",
        action="store_true",
        help="WMM: the arm's motors do not add gravity compensation",
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--realtime", action="store_true", help="1 kHz with deadlines (default)")
    mode.add_argument("--lockstep", action="store_true", help="wait for each command")
    parser.add_argument("--steps", type=int, help="stop after this many commands")
    parser.add_argument(
        "--miss-limit",
        type=int,
        default=CONSECUTIVE_MISS_LIMIT,
        help=f"consecutive misses that trip the reflex (a real FR3: {CONSECUTIVE_MISS_LIMIT})",
    )
    parser.add_argument("--log", help="lock-step: save every state to this .npz")
    parser.add_argument("--stats", help="save every round-trip / jitter sample to this .npz")
    parser.add_argument("--verbose", action="store_true")
    add_rt_arguments(parser)
    add_zenoh_arguments(parser, hub=True)


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic emulator`."""
    return serve(
        EmulatorRunConfig(
            model=ns.model,
            robot_id=ns.robot,
            scenario=ns.scenario,
            no_obstacle=ns.no_obstacle,
            realtime=not ns.lockstep,
            steps=ns.steps,
            zenoh=options_from_args(ns),
            log_file=ns.log,
            stats_file=ns.stats,
            arm_gravity_compensation=not ns.no_arm_gravity_compensation,
            miss_limit=ns.miss_limit,
            # lock-step has no deadline and runs as fast as it can: at SCHED_FIFO it would
            # take the CPUs from everything else on the machine, so it runs at normal priority
            rt=rt_from_args(ns) if not ns.lockstep else RealtimeConfig(enabled=False),
        )
    )


def serve(cfg: EmulatorRunConfig) -> int:
    """Serve the emulated robot until a signal (or ``steps`` commands in lock-step)."""
    from rabic_scenarios.catalog import initial_state, scenario_for
    from rabic_scenarios.factories import make_backend
    from rabic_scenarios.lockstep import RobotSideLog
    from robot_runtime.endpoint import RobotEndpoint
    from robot_runtime.lease import CommandLease
    from robot_runtime.loop import LoopConfig, RobotLoop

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
        recorder = RobotSideLog(backend, cfg.steps, meta.dof)
    try:
        with open_session(cfg.zenoh) as session:
            endpoint = RobotEndpoint(session, meta, CommandLease(), miss_limit=cfg.miss_limit)
            if cfg.stats_file:
                endpoint.monitor.keep_all_samples(max(cfg.steps or 0, 600_000))
            loop = RobotLoop(
                backend,
                endpoint,
                LoopConfig(realtime=cfg.realtime, steps=cfg.steps, rt=cfg.rt),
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
                save_stats(cfg.stats_file, endpoint.monitor, health)
    finally:
        if recorder is not None and cfg.log_file:
            recorder.save(cfg.log_file)
        backend.close()
    return 0
