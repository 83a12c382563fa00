"""Zenoh side of the dashboard: one robot's streams into ring buffers (robot discovery is
:class:`rabic_contract.discovery.Discovery`, shared with the Foxglove bridge).

No Python callback runs per sample: ``state`` (1 kHz) goes into a one-slot
:class:`zenoh.handlers.RingChannel` and ``telemetry`` (<= 50 Hz) and ``health`` (~10 Hz)
into bounded rings, all filled by Zenoh's own threads. The dashboard's update loop calls
:meth:`RobotFeed.drain` at 20 Hz, which decodes what arrived since the last call and takes
only the newest state: Python never sees 98 % of the states, and the process wakes 20
times a second, not 1060. (Thread wake-ups are what costs on a small VM: ~0.1 ms each.)
A ring drops its oldest entries when full, so a slow dashboard never blocks Zenoh.
"""

from __future__ import annotations

import contextlib
import logging
import time

import numpy as np
import zenoh

from dashboard.buffers import SeriesBuffer
from dashboard.config import DashboardConfig
from dashboard.status import MissRateWindow
from rabic_contract.codec import RejectCounter, decode_health, decode_state, decode_telemetry
from rabic_contract.discovery import Discovery
from rabic_contract.errors import DecodeError
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import HealthMsg, StateMsg, TelemetryMsg
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import RobotMeta

log = logging.getLogger("rabic.dashboard")

TELEMETRY_HZ_MAX = 50.0
HEALTH_HZ = 10.0
TELEMETRY_RING = 256
"""Telemetry messages kept between two drains (5 s at 50 Hz)."""
HEALTH_RING = 64


def telemetry_rows(msg: TelemetryMsg) -> dict[str, np.ndarray]:
    """The plotted telemetry channels of one message.

    ``e_r`` is θr − θ and ``e_d`` is θd − θ [rad]. RABIC sends ``e = θr − q`` and θr,
    so ``θd − q = θd − θr + e``; PD has no impedance reference (θr = θd) and sends
    ``e = θd − q`` for both.
    """
    e = np.asarray(msg.e_rad)
    e_d = np.asarray(msg.theta_d_rad) - np.asarray(msg.theta_r_rad) + e if msg.theta_r_rad is not None else e
    return {"e_r": e, "e_d": e_d, "tau": np.asarray(msg.tau_Nm)}


class RobotFeed:
    """The subscriptions of one robot, filling ring buffers for the GUI.

    Attributes:
        meta: the robot's description.
        telemetry: rows ``e_r``, ``e_d`` [rad] and ``tau`` [Nm] per telemetry message,
            against the robot time of the state they were computed from [s].
        adaptive: rows ``phi`` (dof·n_terms, row-major) and ``psi`` (dof) of RABIC telemetry;
            None until the first RABIC message.
        state: rows ``tau_ext`` [Nm], ``contact`` [N] of the sampled states (one per drain).
        health: rows ``rtt`` (p50, p99 [µs]) and ``success`` (the lowest since the previous
            message, :attr:`~rabic_contract.messages.HealthMsg.success_rate_low`) per health
            message, against ``tick · period`` [s].
        latest_state, latest_telemetry, latest_health: newest decoded messages.
        last_rx_ns: receive time per stream (``state``, ``telemetry``, ``health``) [ns].
        miss_window: recent miss rate from the health counters.
        rejected: undecodable messages by reason.
    """

    def __init__(self, session: zenoh.Session, meta: RobotMeta, cfg: DashboardConfig) -> None:
        """Subscribe to the robot's streams (nothing is decoded until :meth:`drain`)."""
        self.meta = meta
        self.cfg = cfg
        self.keys = RobotKeys.for_robot(meta.robot_id)
        dof = meta.dof
        self._history_s = cfg.history_s
        self.telemetry = SeriesBuffer(self._capacity(TELEMETRY_HZ_MAX), {"e_r": dof, "e_d": dof, "tau": dof})
        self.adaptive: SeriesBuffer | None = None
        self.state = SeriesBuffer(self._capacity(cfg.scene_hz), {"tau_ext": dof, "contact": 1})
        self.health = SeriesBuffer(self._capacity(HEALTH_HZ), {"rtt": 2, "success": 1})
        self.latest_state: StateMsg | None = None
        self.latest_telemetry: TelemetryMsg | None = None
        self.latest_health: HealthMsg | None = None
        self.last_rx_ns = {"state": 0, "telemetry": 0, "health": 0}
        self.counts = {"state": 0, "telemetry": 0, "health": 0}
        self.miss_window = MissRateWindow(2.0)
        self.rejected = RejectCounter()
        self.restarts = 0
        self._rlog = RateLimitedLog(log)
        self._tel_sub = session.declare_subscriber(
            self.keys.telemetry, zenoh.handlers.RingChannel(TELEMETRY_RING)
        )
        self._health_sub = session.declare_subscriber(
            self.keys.health, zenoh.handlers.RingChannel(HEALTH_RING)
        )
        self._state_sub = session.declare_subscriber(self.keys.monitor, zenoh.handlers.RingChannel(1))

    def _capacity(self, rate_hz: float) -> int:
        return int(self._history_s * rate_hz * 1.25) + 16

    # ---------------------------------------------------------------- receivers
    def _rejected(self, what: str, exc: DecodeError) -> None:
        self.rejected.add(exc)
        self._rlog.warning(exc.reason, "dropped %s from %r: %s", what, self.meta.robot_id, exc)

    def drain(self, now_ns: int | None = None) -> int:
        """Decode what arrived since the last call (all telemetry and health, the newest state).

        Args:
            now_ns: receive time to record [ns] (default: now).

        Returns:
            Number of messages taken.
        """
        rx = time.monotonic_ns() if now_ns is None else now_ns
        taken = 0
        dof = self.meta.dof
        while (sample := self._tel_sub.try_recv()) is not None:
            taken += 1
            try:
                self.add_telemetry(decode_telemetry(sample.payload.to_bytes(), dof), rx)
            except DecodeError as exc:
                self._rejected("telemetry", exc)
        while (sample := self._health_sub.try_recv()) is not None:
            taken += 1
            try:
                self.add_health(decode_health(sample.payload.to_bytes()), rx)
            except DecodeError as exc:
                self._rejected("health", exc)
        sample = self._state_sub.try_recv()
        if sample is not None:
            taken += 1
            try:
                self.add_state(decode_state(sample.payload.to_bytes(), dof), rx)
            except DecodeError as exc:
                self._rejected("state", exc)
        return taken

    def add_telemetry(self, msg: TelemetryMsg, rx_ns: int) -> None:
        """Store one telemetry message received at ``rx_ns``."""
        if self.telemetry.append(msg.time_s, telemetry_rows(msg)):
            self.restarts += 1
        if msg.phi_hat is not None and msg.psi_hat is not None:
            phi = np.asarray(msg.phi_hat).reshape(-1)
            buf = self.adaptive
            if buf is None or buf.widths["phi"] != phi.shape[0]:
                buf = SeriesBuffer(
                    self._capacity(TELEMETRY_HZ_MAX), {"phi": phi.shape[0], "psi": self.meta.dof}
                )
                self.adaptive = buf
            buf.append(msg.time_s, {"phi": phi, "psi": msg.psi_hat})
        self.latest_telemetry = msg
        self.last_rx_ns["telemetry"] = rx_ns
        self.counts["telemetry"] += 1

    def add_health(self, msg: HealthMsg, rx_ns: int) -> None:
        """Store one health message received at ``rx_ns``."""
        t = msg.tick * self.meta.period_s
        rtt = (msg.rtt_us.p50_us, msg.rtt_us.p99_us)
        # the lowest since the previous message: a dip between two messages shows on the chart
        self.health.append(t, {"rtt": rtt, "success": (msg.success_rate_low,)})
        self.miss_window.add(rx_ns, msg.cycles, msg.misses)
        self.latest_health = msg
        self.last_rx_ns["health"] = rx_ns
        self.counts["health"] += 1

    def add_state(self, msg: StateMsg, rx_ns: int) -> None:
        """Store one (sampled) state received by ``rx_ns``."""
        st = msg.state
        if self.state.append(st.time_s, {"tau_ext": st.tau_ext_Nm, "contact": (st.contact_force_N,)}):
            self.restarts += 1
        self.latest_state = msg
        self.last_rx_ns["state"] = rx_ns
        self.counts["state"] += 1

    def close(self) -> None:
        """Undeclare the subscribers (the session stays open)."""
        for sub in (self._tel_sub, self._health_sub, self._state_sub):
            with contextlib.suppress(zenoh.ZError):
                sub.undeclare()


__all__ = ["Discovery", "RobotFeed", "telemetry_rows"]
