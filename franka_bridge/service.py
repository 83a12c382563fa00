"""`rabic bridge franka`: connect the FR3, open the robot's Zenoh interface, run the loop."""

from __future__ import annotations

import logging
from collections.abc import Callable

import zenoh

from franka_bridge.bridge import CommandSource, FrankaBridge
from franka_bridge.config import BridgeConfig
from franka_bridge.franka_backend import FrankaRobot
from franka_bridge.record import CycleRecord
from rabic_contract.proc import run_until_signal
from rabic_contract.zenoh_config import open_session
from robot_runtime.endpoint import RobotEndpoint
from robot_runtime.lease import CommandLease

log = logging.getLogger("rabic.bridge")

CommandsFactory = Callable[[zenoh.Session, RobotEndpoint], CommandSource]
"""Builds the bridge's command source on its open session and endpoint (the endpoint's
lease, meta and keys are there to use)."""


def run(cfg: BridgeConfig, commands: CommandsFactory | None = None) -> int:
    """Serve the robot until a signal; returns the exit code (0: clean stop).

    Args:
        cfg: the bridge's settings.
        commands: where the torques come from (default: the lease holder over Zenoh; the
            `rabic bridge franka --controller` option passes a controller computed in the loop).

    Raises:
        FrankaMissing: pylibfranka is not installed.
        RobotUnavailable: the robot does not answer.
        RealtimeUnavailable: ``--realtime-config enforce`` and libfranka refused.
        SessionOpenError: the Zenoh hub port is taken.
    """
    robot = FrankaRobot(cfg)
    record = CycleRecord(cfg.record_cycles, robot.meta.dof) if cfg.record_file else None
    bridge: FrankaBridge | None = None
    try:
        with open_session(cfg.zenoh) as session:
            endpoint = RobotEndpoint(session, robot.meta, CommandLease())
            source = commands(session, endpoint) if commands is not None else None
            bridge = FrankaBridge(robot, endpoint, cfg, commands=source, record=record)
            zc = cfg.zenoh
            listen = zc.config_file or ", ".join(zc.default_listen())
            log.info(
                "bridge ready: FR3 at %s (%s, RealtimeConfig.%s) as robot %r, scene %r, zenoh %s; "
                "deadline %.0f µs, miss limit %d, tau_ext from %s; commands %s",
                cfg.robot_ip,
                robot.meta.model,
                robot.realtime,
                robot.meta.robot_id,
                robot.meta.scene,
                listen,
                cfg.deadline_us,
                cfg.miss_limit,
                cfg.tau_ext_source,
                "from the lease holder over Zenoh"
                if source is None
                else f"computed in the loop ({source.driver()})",
            )
            try:
                run_until_signal(bridge.run, bridge.stop, name="franka-bridge")
            finally:
                health = endpoint.health(robot.state.tick, bridge.mode)
                endpoint.publish_health(health)
                bridge.commands.close()
                endpoint.close()
            log.info(
                "bridge stopped: %d cycles, %d misses, %d stale, %d rejected %s, max consecutive "
                "misses %d, min success rate %.2f, rtt p50 %.0f µs p99 %.0f µs, robot cycles lost %d, "
                "safe stops %d, libfranka errors %d, torques guarded %d",
                health.cycles,
                health.misses,
                health.stale,
                sum(health.rejected.values()),
                health.rejected,
                health.consecutive_misses_max,
                health.success_rate_min,
                health.rtt_us.p50_us,
                health.rtt_us.p99_us,
                bridge.robot_cycles_lost,
                bridge.sup.stops,
                bridge.faults,
                bridge.shaper.guarded,
            )
    finally:
        robot.close()
        if record is not None and cfg.record_file:
            record.save(cfg.record_file)
    return 1 if bridge is not None and bridge.offline else 0
