"""`rabic controller`: the controller process."""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from rabic_contract.proc import run_until_signal
from rabic_contract.rt import RealtimeConfig, add_rt_arguments, rt_from_args
from rabic_contract.zenoh_config import ZenohOptions, add_zenoh_arguments, open_session, options_from_args

if TYPE_CHECKING:
    from rabic_contract.clock import LatencyStats

log = logging.getLogger("rabic.controller")


@dataclass(frozen=True)
class ControllerRunConfig:
    """What `rabic controller` was asked to do."""

    robot_id: str
    controller: str = "rabic"
    scenario: str | None = None
    params_file: str | None = None
    controller_id: str = ""
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    steps: int | None = None
    align_first: bool = True
    meta_timeout_s: float = 10.0
    log_file: str | None = None
    stats_file: str | None = None
    rt: RealtimeConfig = field(default_factory=RealtimeConfig)
    skip_superseded: bool = True


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic controller`."""
    parser.add_argument("--robot", required=True, help="robot id")
    parser.add_argument("--controller", choices=("rabic", "pd"), default="rabic")
    parser.add_argument("--scenario", help="desired trajectory of this scenario")
    parser.add_argument("--params", help="controller parameter TOML")
    parser.add_argument("--id", help="controller id (default: KIND@ROBOT)")
    parser.add_argument("--steps", type=int, help="stop after this many states")
    parser.add_argument("--meta-timeout", type=float, default=10.0, help="wait this long for the robot [s]")
    parser.add_argument("--log", help="with --steps: save the controller internals to this .npz")
    parser.add_argument(
        "--stats",
        help="save the time of every control step (state received → command sent) to this .npz at exit",
    )
    parser.add_argument(
        "--scenario-start",
        action="store_true",
        help="the robot starts at θd(0): start the reference at θd (scenario runs)",
    )
    parser.add_argument(
        "--answer-every-state",
        dest="skip_superseded",
        action="store_false",
        help="after falling behind, answer every queued state in order (each too late) instead of "
        "only the newest, as libfranka does (the default)",
    )
    parser.add_argument("--verbose", action="store_true")
    add_rt_arguments(parser)
    add_zenoh_arguments(parser)


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic controller`."""
    return serve(
        ControllerRunConfig(
            robot_id=ns.robot,
            controller=ns.controller,
            scenario=ns.scenario,
            params_file=ns.params,
            controller_id=ns.id or "",
            zenoh=options_from_args(ns),
            steps=ns.steps,
            meta_timeout_s=ns.meta_timeout,
            log_file=ns.log,
            stats_file=ns.stats,
            align_first=not ns.scenario_start,
            rt=rt_from_args(ns),
            skip_superseded=ns.skip_superseded,
        )
    )


def serve(cfg: ControllerRunConfig) -> int:
    """Connect to the robot, check it, claim it and control it until a signal."""
    from controller_service.node import ControllerNode, ControllerNodeConfig
    from rabic_scenarios.catalog import scenario_for
    from rabic_scenarios.factories import build_controllers
    from rabic_scenarios.lockstep import ControllerSideLog

    cid = cfg.controller_id or f"{cfg.controller}@{cfg.robot_id}"
    node_cfg = ControllerNodeConfig(
        robot_id=cfg.robot_id,
        controller_id=cid,
        steps=cfg.steps,
        align_first=cfg.align_first,
        meta_timeout_s=cfg.meta_timeout_s,
        rt=cfg.rt,
        skip_superseded=cfg.skip_superseded,
        step_samples=max(cfg.steps or 0, STATS_SAMPLES) if cfg.stats_file else 10_000,
    )
    with open_session(cfg.zenoh) as session:
        node = ControllerNode(session, node_cfg)
        meta = node.connect()
        scenario = scenario_for(meta.model if meta.model in ("fr3", "wmm") else "fr3", cfg.scenario)
        controllers = build_controllers(
            scenario.model, scenario.trajectory(), meta.period_s, cfg.params_file, cfg.controller
        )
        node.use(controllers, cfg.controller)
        recorder = None
        if cfg.log_file and cfg.steps:
            phi_hat = controllers[cfg.controller].signals().get("phi_hat")  # (dof, n_terms)
            n_terms = 1 if phi_hat is None else int(phi_hat.shape[1])
            recorder = ControllerSideLog(cfg.steps, meta.dof, n_terms)
            node.on_state = recorder
        node.claim()
        log.info(
            "controller %r: %s (%s) on robot %r (%s, %d joints), trajectory of scenario %s",
            cid,
            cfg.controller,
            node.controller.params_name,
            meta.robot_id,
            meta.model,
            meta.dof,
            scenario.name,
        )
        try:
            served = run_until_signal(node.run, node.stop, name="control")
        finally:
            node.release()  # if run() did not (it gives the lease back before it stops answering)
            if recorder is not None and cfg.log_file:
                recorder.save(cfg.log_file)
            if cfg.stats_file:
                save_step_stats(cfg.stats_file, node.step_us)
        step = node.step_us.summary()
        log.info(
            "controller stopped: %d states served, %d restarts, %d stale events, %d rejected, "
            "%d out of order, %d repeated, %d superseded (queued and already late: skipped); "
            "control step (state received → command sent) µs over "
            "the last %d: p50 %.0f, p99 %.0f, max %.0f",
            served,
            node.resets,
            node.stale_events,
            node.rejected.total,
            node.out_of_order,
            node.repeated,
            node.superseded,
            len(node.step_us),
            step.p50_us,
            step.p99_us,
            step.max_us,
        )
    return 0


STATS_SAMPLES = 600_000
"""With ``--stats``: the step times kept, at least (10 min at 1 kHz; ``--steps`` more)."""


def save_step_stats(path: str, steps: LatencyStats) -> None:
    """The ``--stats`` file: ``step_us``, every step time kept, oldest first [µs]."""
    import numpy as np

    np.savez(path, step_us=np.array(steps.samples(), dtype=np.float64))
