"""The controller process around the control math: Zenoh in, torque out.

Reads the robot's ``meta`` first (refusing a dof or schema mismatch), claims the command
lease, then for every ``state`` computes the controller and publishes the ``command``
carrying the state's seq, plus ``telemetry`` decimated to <= 50 Hz. A robot silent for
more than 50 ms is reported stale; on its return the controller restarts on the moving
robot (integrators and estimates reset, reference aligned, rate limiter from the torque
the robot applies), so there is no torque jump.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh

from controller_service.base import Controller
from rabic_contract.codec import (
    CommandEncoder,
    RejectCounter,
    decode_control,
    decode_control_reply,
    decode_meta,
    decode_state,
    encode_control,
    encode_control_reply,
    encode_telemetry,
)
from rabic_contract.errors import DecodeError, RabicError, RobotUnavailable, SchemaMismatch
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import (
    SCHEMA_VERSION,
    VERB_CLAIM,
    VERB_RELEASE,
    VERB_SWITCH_CONTROLLER,
    ControlMsg,
    ControlReply,
    StateMsg,
    TelemetryMsg,
)
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import MODE_ESTOP, MODE_MOVE, MODE_REFLEX, RobotMeta
from rabic_contract.rt import lock_memory, make_thread_realtime

log = logging.getLogger("rabic.controller")

_STOP = b"\x01"

StateHook = Callable[[StateMsg, Controller], None]


class LeaseRefused(RabicError, PermissionError):
    """Another controller holds the robot's command lease."""


@dataclass(frozen=True, slots=True)
class ControllerNodeConfig:
    """How the controller node runs.

    Attributes:
        robot_id: the robot to control.
        controller_id: this controller's id (lease holder, command sender).
        telemetry_hz: telemetry rate [Hz], <= 50.
        stale_after_ms: a robot silent this long is stale [ms].
        meta_timeout_s: how long to wait for the robot's meta [s].
        steps: exit after this many states (None: run until stopped).
        align_first: align the reference to the robot at the first state (a scenario run
            from θd(0) uses False, as the in-process runner does).
        rt: SCHED_FIFO for the control thread and locked memory, where permitted.
        rt_cpus: pin the control thread to these CPUs.
    """

    robot_id: str
    controller_id: str
    telemetry_hz: float = 50.0
    stale_after_ms: float = 50.0
    meta_timeout_s: float = 10.0
    steps: int | None = None
    align_first: bool = True
    rt: bool = False
    rt_cpus: frozenset[int] = frozenset()


def fetch_meta(session: zenoh.Session, robot_id: str, timeout_s: float) -> RobotMeta:
    """Query the robot's ``meta``; retry until ``timeout_s``.

    Raises:
        SchemaMismatch: the robot speaks another schema version.
        RobotUnavailable: no robot answered in time.
    """
    keys = RobotKeys.for_robot(robot_id)
    deadline = time.monotonic() + timeout_s
    while True:
        for reply in session.get(keys.meta, timeout=1.0):
            if reply.ok is None:
                continue
            try:
                return decode_meta(reply.ok.payload.to_bytes()).meta
            except DecodeError as exc:
                if exc.reason == "version":
                    raise SchemaMismatch(
                        f"robot {robot_id!r} speaks another schema version ({exc}); this "
                        f"controller speaks version {SCHEMA_VERSION}"
                    ) from None
                raise SchemaMismatch(f"robot {robot_id!r} sent an invalid meta: {exc}") from None
        if time.monotonic() > deadline:
            raise RobotUnavailable(
                f"no robot {robot_id!r} answered on {keys.meta} within {timeout_s:.0f} s "
                "(is the emulator or bridge running, and on the same zenoh network?)"
            )
        time.sleep(0.1)


def control_request(
    session: zenoh.Session,
    robot_id: str,
    sender: str,
    verb: str,
    arg: str = "",
    timeout_s: float = 2.0,
) -> list[ControlReply]:
    """Send a control verb as a query; return the replies (robot and/or controller)."""
    keys = RobotKeys.for_robot(robot_id)
    msg = ControlMsg(
        sender_id=sender,
        seq=int(time.monotonic_ns() & 0xFFFFFFFF),
        t_send_ns=time.monotonic_ns(),
        verb=verb,
        arg=arg,
    )
    replies = []
    for reply in session.get(keys.control, payload=encode_control(msg), timeout=timeout_s):
        if reply.ok is not None:
            try:
                replies.append(decode_control_reply(reply.ok.payload.to_bytes()))
            except DecodeError:
                continue
    return replies


class ControllerNode:
    """One controller serving one robot over Zenoh."""

    def __init__(
        self,
        session: zenoh.Session,
        cfg: ControllerNodeConfig,
        *,
        on_state: StateHook | None = None,
    ) -> None:
        self.session = session
        self.controllers: dict[str, Controller] = {}
        self.active = ""
        self._pending_switch = ""
        self.cfg = cfg
        self.keys = RobotKeys.for_robot(cfg.robot_id)
        self.on_state = on_state
        self.rejected = RejectCounter()
        self._rlog = RateLimitedLog(log)
        self.meta: RobotMeta | None = None
        self.states = 0
        self.resets = 0
        self.stale = False
        self.stale_events = 0
        self._last_rx_ns = 0
        self._stop = False
        self._telemetry_seq = 0
        self._wake: zenoh.Publisher | None = None

    @property
    def controller(self) -> Controller:
        """The active controller."""
        return self.controllers[self.active]

    def connect(self) -> RobotMeta:
        """Fetch the robot's meta (schema checked by the decoder).

        Raises:
            SchemaMismatch: the robot speaks another schema version.
            RobotUnavailable: no robot answered.
        """
        self.meta = fetch_meta(self.session, self.cfg.robot_id, self.cfg.meta_timeout_s)
        return self.meta

    def use(self, controllers: dict[str, Controller], active: str) -> None:
        """Install the controllers (all of the robot's dof) and pick the active one.

        Raises:
            SchemaMismatch: a controller's dof differs from the robot's.
        """
        meta = self.meta
        assert meta is not None, "call connect() first"
        if active not in controllers:
            raise ValueError(f"controller {active!r} not in {sorted(controllers)}")
        for kind, ctrl in controllers.items():
            if ctrl.dof != meta.dof:
                raise SchemaMismatch(
                    f"robot {meta.robot_id!r} ({meta.model}) has {meta.dof} joints "
                    f"{list(meta.joint_names)}, the {kind} parameters "
                    f"{ctrl.params_name!r} have {ctrl.dof}: use parameters for this robot"
                )
        self.controllers = dict(controllers)
        self.active = active

    def claim(self) -> None:
        """Claim the robot's command lease.

        Raises:
            LeaseRefused: another controller holds it.
            RobotUnavailable: the robot did not answer.
        """
        meta = self.meta
        assert meta is not None, "call connect() first"
        replies = control_request(self.session, self.cfg.robot_id, self.cfg.controller_id, VERB_CLAIM)
        robot = [r for r in replies if r.responder_id == meta.robot_id]
        if not robot:
            raise RobotUnavailable(f"robot {meta.robot_id!r} did not answer the lease claim")
        if not robot[0].ok:
            raise LeaseRefused(
                f"robot {meta.robot_id!r} refused the command lease: it is held by "
                f"controller {robot[0].lease_holder!r}; stop that controller first"
            )

    def release(self) -> None:
        """Give the lease back (best effort)."""
        with contextlib.suppress(zenoh.ZError):
            control_request(
                self.session, self.cfg.robot_id, self.cfg.controller_id, VERB_RELEASE, timeout_s=0.5
            )

    def _on_control(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            msg = decode_control(payload)
        except DecodeError:
            return
        if msg.verb != VERB_SWITCH_CONTROLLER:
            return
        ok = msg.arg in self.controllers
        if ok:
            self._pending_switch = msg.arg
            log.info("switching to %s (requested by %r)", msg.arg, msg.sender_id)
        reply = ControlReply(
            responder_id=self.cfg.controller_id,
            seq=msg.seq,
            t_send_ns=time.monotonic_ns(),
            request_seq=msg.seq,
            verb=msg.verb,
            ok=ok,
            reason="" if ok else "unknown_controller",
        )
        query.reply(self.keys.control, encode_control_reply(reply))

    def stop(self) -> None:
        """End :meth:`run` (from another thread or a signal handler)."""
        self._stop = True
        wake = self._wake
        if wake is not None:
            wake.put(_STOP)

    def _watchdog(self) -> None:
        limit = int(self.cfg.stale_after_ms * 1e6)
        while not self._stop:
            time.sleep(0.005)
            last = self._last_rx_ns
            if last and not self.stale and time.monotonic_ns() - last > limit:
                self.stale = True
                self.stale_events += 1
                log.warning(
                    "robot %r stale: no state for %.0f ms; will restart on its return",
                    self.cfg.robot_id,
                    (time.monotonic_ns() - last) * 1e-6,
                )

    def run(self) -> int:
        """Serve until stopped (or ``steps`` states); returns the number of states served."""
        meta = self.meta
        assert meta is not None and self.controllers, "call connect() and use() first"
        cfg = self.cfg
        s = self.session
        sub = s.declare_subscriber(self.keys.state, zenoh.handlers.RingChannel(2))
        self._wake = s.declare_publisher(self.keys.state, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        pub = s.declare_publisher(
            self.keys.command,
            express=True,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
        )
        tele = s.declare_publisher(self.keys.telemetry)
        ctl = s.declare_queryable(self.keys.control, self._on_control)
        encoder = CommandEncoder(cfg.controller_id, meta.dof)
        tele_every = max(1, round(1.0 / (meta.period_s * min(cfg.telemetry_hz, 50.0))))
        watchdog = threading.Thread(target=self._watchdog, name="stale-watchdog", daemon=True)
        watchdog.start()
        if cfg.rt:
            make_thread_realtime(70, set(cfg.rt_cpus) or None)
            lock_memory()
        first = True
        last_mode = MODE_MOVE
        last_time = -1.0
        cmd_seq = 0
        try:
            while not self._stop and (cfg.steps is None or self.states < cfg.steps):
                payload = sub.recv().payload.to_bytes()
                if payload[:1] == _STOP:
                    break
                now = time.monotonic_ns()
                try:
                    msg = decode_state(payload, meta.dof)
                except DecodeError as exc:
                    self.rejected.add(exc)
                    self._rlog.warning(exc.reason, "rejected state: %s", exc)
                    continue
                st = msg.state
                ctrl = self.controller
                restart = (
                    first
                    or self.stale
                    or st.time_s < last_time
                    or (st.mode == MODE_MOVE and last_mode in (MODE_REFLEX, MODE_ESTOP))
                )
                if self._pending_switch:
                    self.active, self._pending_switch = self._pending_switch, ""
                    ctrl = self.controller
                    restart = True
                if restart:
                    if not first:
                        self.resets += 1
                        log.info("restarting %s on the moving robot at t = %.3f s", ctrl.kind, st.time_s)
                    ctrl.reset(
                        st.time_s,
                        st.q_rad,
                        st.dq_rad_per_s,
                        st.tau_cmd_Nm,
                        align_reference=cfg.align_first if first else True,
                    )
                    first = False
                    self.stale = False
                self._last_rx_ns = now
                last_time = st.time_s
                last_mode = st.mode
                tau = ctrl.compute(st.time_s, st.q_rad, st.dq_rad_per_s, st.tau_ext_Nm)
                pub.put(encoder.encode(tau, msg.seq, cmd_seq))
                cmd_seq += 1
                self.states += 1
                if self.on_state is not None:
                    self.on_state(msg, ctrl)
                if st.tick % tele_every == 0:
                    tele.put(encode_telemetry(self._telemetry(msg, ctrl)))
        finally:
            self._stop = True
            watchdog.join(timeout=1.0)
            for entity in (ctl, sub):
                entity.undeclare()
            wake, self._wake = self._wake, None
            for p in (tele, pub, wake):
                p.undeclare()
        return self.states

    def _telemetry(self, msg: StateMsg, ctrl: Controller) -> TelemetryMsg:
        self._telemetry_seq += 1
        st = msg.state
        rabic = ctrl.kind == "rabic"

        def opt(name: str) -> np.ndarray | None:
            return np.array(getattr(ctrl, name), dtype=np.float64) if rabic else None

        return TelemetryMsg(
            controller_id=self.cfg.controller_id,
            seq=self._telemetry_seq,
            t_send_ns=time.monotonic_ns(),
            controller=ctrl.kind,
            params_name=ctrl.params_name,
            tick=st.tick,
            time_s=st.time_s,
            theta_d_rad=np.array(ctrl.theta_d, dtype=np.float64),
            e_rad=np.array(ctrl.e, dtype=np.float64),
            tau_Nm=np.array(ctrl.tau, dtype=np.float64),
            theta_r_rad=opt("theta_r"),
            xi1=opt("xi1"),
            xi2=opt("xi2"),
            z=opt("z"),
            phi_hat=opt("phi_hat"),
            psi_hat=opt("psi_hat"),
        )
