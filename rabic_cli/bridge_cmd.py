"""`rabic bridge franka`: the FR3 bridge of :mod:`franka_bridge`, its torques from a controller
process over Zenoh (the default: `rabic controller --robot fr3` drives it) or from RABIC / PD
computed inside the bridge's 1 kHz loop (``--controller rabic|pd``).

Why in the loop: libfranka leaves a cycle ~300-500 µs from the state's arrival to the
torque. Through Zenoh the round trip to a controller process is ~400 µs p50 on a 2-core
machine (most of it the transport's floor; `rabic bench bridge` measures both paths on
franky-sim), so a share of cycles is missed there; computed in the loop the same law takes
~100-200 µs from read to write. Everything else stays as it is: states, health and the
controller's telemetry (50 Hz) are published on Zenoh, so the dashboard, the recorder and
Foxglove see the same streams; e-stop, recover and scenario restart work on the control key;
the bridge's deadline, hold, safe stop and torque checks apply to the in-loop commands as
to any. The in-loop controller holds the command lease (a controller process's claim is
refused, it names the holder). This module wires a controller to the bridge, so it is roof
code: the bridge itself never imports the controller.
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np
import zenoh

from controller_service.base import Controller, warm_up
from controller_service.telemetry import telemetry_every, telemetry_of
from franka_bridge import cli as bridge_cli
from rabic_contract.codec import encode_telemetry
from rabic_contract.robot import RobotState
from robot_runtime.endpoint import RobotEndpoint
from robot_runtime.lease import CommandLease

log = logging.getLogger("rabic.bridge")

ZENOH = "zenoh"
CONTROLLERS = (ZENOH, "rabic", "pd")
TELEMETRY_HZ = 50.0

FloatArray = np.ndarray


class InloopController:
    """A controller computed inside the bridge's loop (a ``CommandSource``).

    It restarts on the robot's state (integrators and estimates reset, reference aligned)
    whenever it did not answer the previous state: at the first state, after a safe stop or
    an idle spell, and when the robot's time goes back (scenario restart). Each torque's
    rate limit runs from the torque the robot applies (its ``tau_cmd``). A torque computed
    after the deadline is returned as a miss, as a late Zenoh command is.

    Attributes:
        controller: the law.
        controller_id: who drives the robot (the lease holder, in health and telemetry).
        restarts: restarts after the first state.
    """

    def __init__(
        self,
        controller: Controller,
        controller_id: str,
        *,
        align_first: bool = True,
        lease: CommandLease | None = None,
        telemetry: zenoh.Publisher | None = None,
        telemetry_every_ticks: int = 20,
    ) -> None:
        self.controller = controller
        self.controller_id = controller_id
        self.align_first = align_first
        self.restarts = 0
        self._lease = lease
        self._tele = telemetry
        self._tele_every = max(1, telemetry_every_ticks)
        self._tele_seq = 0
        self._tele_due: RobotState | None = None
        self._last_seq = -1
        self._last_time = -1.0
        self._first = True
        warm_up(controller)  # the first state resets it
        if lease is not None:
            lease.claim(controller_id)

    def driver(self) -> str:
        """Always this controller."""
        return self.controller_id

    def wait(self, seq: int, state: RobotState, deadline_ns: int) -> tuple[FloatArray, int] | None:
        """Compute the torque for ``state``; None if it was ready only after the deadline."""
        ctrl, st = self.controller, state
        if self._first or seq != self._last_seq + 1 or st.time_s < self._last_time:
            ctrl.reset(
                st.time_s,
                st.q_rad,
                st.dq_rad_per_s,
                st.tau_cmd_Nm,
                align_reference=self.align_first if self._first else True,
            )
            if not self._first:
                self.restarts += 1
                log.info("restarting %s on the robot at t = %.3f s", ctrl.kind, st.time_s)
            self._first = False
        self._last_seq, self._last_time = seq, st.time_s
        if self._lease is not None:
            self._lease.claim(self.controller_id)  # held for good (re-taken if ever released)
        ctrl.limiter.set_last(st.tau_cmd_Nm)
        tau = ctrl.compute(st.time_s, st.q_rad, st.dq_rad_per_s, st.tau_ext_Nm)
        now = time.monotonic_ns()
        if self._tele is not None and st.tick % self._tele_every == 0:
            self._tele_due = st
        return (tau, now) if now <= deadline_ns else None

    def after_write(self) -> None:
        """Publish the telemetry of this cycle's tick, if due (after the torque is written)."""
        st, self._tele_due = self._tele_due, None
        if st is None or self._tele is None:
            return
        self._tele_seq += 1
        msg = telemetry_of(self.controller, self.controller_id, self._tele_seq, st.tick, st.time_s)
        self._tele.put(encode_telemetry(msg))

    def close(self) -> None:
        """Undeclare the telemetry publisher and give the lease back."""
        if self._tele is not None:
            self._tele.undeclare()
            self._tele = None
        if self._lease is not None:
            self._lease.release(self.controller_id)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``bridge`` subcommands, with the in-loop controller options on ``franka``."""
    p = bridge_cli.add_arguments(parser)
    g = p.add_argument_group("controller in the loop (instead of a controller process over Zenoh)")
    g.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=ZENOH,
        help="zenoh: the lease holder's commands (default; run `rabic controller --robot ID`); "
        "rabic or pd: that controller computed inside the bridge's 1 kHz loop (no Zenoh between "
        "the state and its torque: FCI's cycle budget), starting at once",
    )
    g.add_argument(
        "--scenario", help="with --controller rabic|pd: the desired trajectory of this scenario (default D)"
    )
    g.add_argument("--params", help="with --controller rabic|pd: controller parameter TOML")
    g.add_argument(
        "--scenario-start",
        action="store_true",
        help="with --controller rabic|pd: the robot starts at θd(0): start the reference at θd",
    )


def run(ns: argparse.Namespace) -> int:
    """Run the bridge, with the controller in the loop if asked."""
    if ns.bridge_cmd != "franka" or ns.controller == ZENOH:
        for opt in ("scenario", "params"):
            if getattr(ns, opt, None):
                log.warning("--%s applies with --controller rabic|pd only: ignored", opt)
        return bridge_cli.run(ns)
    from franka_bridge.service import run as run_franka
    from rabic_scenarios.catalog import scenario_for
    from rabic_scenarios.factories import build_controllers

    cfg = bridge_cli.config_from_args(ns)
    scenario = scenario_for("fr3", ns.scenario or "D")
    kind: str = ns.controller

    def commands(session: zenoh.Session, endpoint: RobotEndpoint) -> InloopController:
        meta = endpoint.meta
        ctrl = build_controllers("fr3", scenario.trajectory(), meta.period_s, ns.params, kind)[kind]
        cid = f"{kind}-inloop@{meta.robot_id}"
        log.info(
            "controller in the loop: %s (%s), trajectory of scenario %s, as %r",
            kind,
            ctrl.params_name,
            scenario.name,
            cid,
        )
        return InloopController(
            ctrl,
            cid,
            align_first=not ns.scenario_start,
            lease=endpoint.lease,
            telemetry=session.declare_publisher(endpoint.keys.telemetry),
            telemetry_every_ticks=telemetry_every(meta.period_s, TELEMETRY_HZ),
        )

    return run_franka(cfg, commands)
