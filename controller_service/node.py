"""The controller process around the control math: Zenoh in, torque out.

Reads the robot's ``meta`` first (refusing a dof or schema mismatch), claims the command
lease, then for every ``state`` computes the controller and publishes the ``command``
carrying the state's seq, plus ``telemetry`` decimated to <= 50 Hz. A robot silent for
more than 50 ms is reported stale; on its return the controller restarts on the moving
robot (integrators and estimates reset, reference aligned), so there is no torque jump.
Every command's rate limit runs from the torque the state says the robot applies (its
``tau_cmd``), as the robot's own limit does: a command the robot would clip is never sent.
After falling behind it answers the newest of the states queued up, not each in turn
(libfranka's rule; :meth:`ControllerNode._superseded`).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from controller_service.base import Controller, warm_up
from controller_service.telemetry import telemetry_every, telemetry_of
from rabic_contract.client import control_request, fetch_meta
from rabic_contract.clock import LatencyStats
from rabic_contract.codec import (
    CommandEncoder,
    RejectCounter,
    StateDecoder,
    decode_control,
    encode_control_reply,
    encode_telemetry,
)
from rabic_contract.errors import DecodeError, RabicError, RobotUnavailable, SchemaMismatch
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import (
    VERB_CLAIM,
    VERB_RELEASE,
    VERB_SWITCH_CONTROLLER,
    ControlReply,
    StateMsg,
    TelemetryMsg,
)
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import MODE_ESTOP, MODE_MOVE, MODE_REFLEX, RobotMeta, RobotState
from rabic_contract.rt import RealtimeConfig, RealtimeScope

log = logging.getLogger("rabic.controller")

_SAFE_STOP = (MODE_REFLEX, MODE_ESTOP)
_NO_FLOOR = 1 << 62

BACK_TO_BACK_PERIODS = 0.8
"""A state whose callback begins within this many periods of the previous callback's end
counts as queued behind it. What makes a skip safe is the age test
(:meth:`ControllerNode._superseded`): a state over a period old can only be answered stale
at a paced robot, whose window for it closed a period after it was sent; this test only
keeps the controller from skipping a state that a lock-step robot waits for, and any value
under one period does that (such a state was sent after our last command, so it is less than
this old). 0.8 rather than the first 0.3: in soak q's first trip a slowed machine handed the
controller three queued states 6 ms old each 0.5-0.6 ms apart, and it answered all three."""

StateHook = Callable[[StateMsg, Controller], None]


class LeaseRefused(RabicError, PermissionError):
    """Another controller holds the robot's command lease."""


class NotConnected(RabicError, RuntimeError):
    """A node method needs what an earlier step provides (``connect``, then ``use``)."""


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
        rt: the process's real-time settings (SCHED_FIFO, pinning, locked memory).
        step_samples: how many of the latest step times :attr:`ControllerNode.step_us`
            keeps (10 000: the last 10 s at 1 kHz; a benchmark asks for the whole run).
        skip_superseded: after falling behind, answer only the newest of the states queued
            up, as libfranka's ``receiveRobotState`` does (see :meth:`ControllerNode._superseded`);
            False answers every one in order, each too late.
    """

    robot_id: str
    controller_id: str
    telemetry_hz: float = 50.0
    stale_after_ms: float = 50.0
    meta_timeout_s: float = 10.0
    steps: int | None = None
    align_first: bool = True
    rt: RealtimeConfig = field(default_factory=RealtimeConfig)
    step_samples: int = 10_000
    skip_superseded: bool = True


class ControllerNode:
    """One controller serving one robot over Zenoh.

    Attributes:
        step_us: the time of each control step [µs], from the state's arrival in the
            subscriber callback to the command's put returning (decode, the law, encode,
            put): the controller's own share of the robot's round trip, what FCI's ~300 µs
            budget for "the user's computation" bounds on a real FR3. The latest
            ``cfg.step_samples`` are kept.
    """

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
        self.step_us = LatencyStats(cfg.step_samples)
        self._rlog = RateLimitedLog(log)
        self.meta: RobotMeta | None = None
        self.states = 0
        self.resets = 0
        self.stale = False
        self.stale_events = 0
        self.out_of_order = 0
        self.repeated = 0
        self.superseded = 0
        self._last_seq = -1
        self._lag_floor_ns = _NO_FLOOR
        self._step_end_ns = 0
        self._period_ns = 1_000_000
        self._last_cmd: bytes | None = None
        self._reclaim = threading.Event()
        self._lost: LeaseRefused | None = None
        self._last_rx_ns = 0
        self._stop = threading.Event()  # end run()
        self._halt = threading.Event()  # answer no more states (after the lease is given back)
        self._holding = False  # the robot granted our lease claim (and it was not released)
        self._step_lock = threading.Lock()
        self._telemetry_seq = 0
        self._first = True
        self._last_time = -1.0
        self._last_mode = MODE_MOVE
        self._cmd_seq = 0
        self._tele_every = 20
        self._cmd_pub: zenoh.Publisher | None = None
        self._tele_pub: zenoh.Publisher | None = None
        self._encoder: CommandEncoder | None = None
        self._states_in = StateDecoder(cfg.robot_id, 1)  # (run() makes the robot's own)
        self._dof = 0

    @property
    def controller(self) -> Controller:
        """The active controller."""
        return self.controllers[self.active]

    def _meta(self) -> RobotMeta:
        """The robot's meta.

        Raises:
            NotConnected: :meth:`connect` has not been called.
        """
        if self.meta is None:
            raise NotConnected("call connect() first: the robot's meta is not known yet")
        return self.meta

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
        meta = self._meta()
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
        self._warm_up()  # run() freezes the heap afterwards, as it enters its real-time scope

    def _warm_up(self, steps: int = 300) -> None:
        """Run each controller on a synthetic state so the first real ticks are not slow
        (first numpy calls, page faults); the first real state resets it anyway."""
        for ctrl in self.controllers.values():
            warm_up(ctrl, steps)

    def claim(self) -> None:
        """Claim the robot's command lease.

        Raises:
            LeaseRefused: another controller holds it.
            RobotUnavailable: the robot did not answer.
        """
        meta = self._meta()
        replies = control_request(
            self.session, self.cfg.robot_id, self.cfg.controller_id, VERB_CLAIM, remote_only=True
        )
        robot = [r for r in replies if r.responder_id == meta.robot_id]
        if not robot:
            raise RobotUnavailable(f"robot {meta.robot_id!r} did not answer the lease claim")
        if not robot[0].ok:
            raise LeaseRefused(
                f"robot {meta.robot_id!r} refused the command lease: it is held by "
                f"controller {robot[0].lease_holder!r}; stop that controller first"
            )
        self._holding = True

    def release(self) -> None:
        """Give the lease back (best effort; nothing to do if it is not held)."""
        if not self._holding:
            return
        self._holding = False
        with contextlib.suppress(zenoh.ZError):
            control_request(
                self.session,
                self.cfg.robot_id,
                self.cfg.controller_id,
                VERB_RELEASE,
                timeout_s=0.5,
                remote_only=True,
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
        self._stop.set()

    def _on_state(self, sample: zenoh.Sample) -> None:
        """One control step, run in the state subscriber's callback (Zenoh's receiving
        thread, so no thread hand-off sits in the round trip): decode, answer a repeated
        state again, drop a reordered one, (re)start if needed, compute, publish."""
        if self._halt.is_set():
            return
        now = time.monotonic_ns()
        try:
            self._step(sample, now)
        finally:
            self._step_end_ns = time.monotonic_ns()

    def _step(self, sample: zenoh.Sample, now: int) -> None:
        msg = self._decode(sample)
        if msg is None:
            return
        with self._step_lock:
            if self._superseded(msg, now) or self._repeated(msg, now) or self._reordered(msg):
                return
            ctrl = self._controller_for(msg.state)
            st = msg.state
            self._last_seq = msg.seq
            self._last_rx_ns = now
            self._last_time = st.time_s
            self._last_mode = st.mode
            # the rate limit runs from the torque the robot applies (libfranka's rule: from
            # the last tau_J_d), not from our last command: after a missed cycle the robot
            # held an older torque, and a robot that starts a motion starts from zero
            ctrl.limiter.set_last(st.tau_cmd_Nm)
            tau = ctrl.compute(st.time_s, st.q_rad, st.dq_rad_per_s, st.tau_ext_Nm)
            if not self._publish_command(tau, msg.seq):
                return
            self.step_us.add_ns(time.monotonic_ns() - now)
            self.states += 1
            if self.on_state is not None:
                self.on_state(msg, ctrl)
            if st.tick % self._tele_every == 0 and self._tele_pub is not None:
                self._tele_pub.put(encode_telemetry(self._telemetry(msg, ctrl)))
            if self.cfg.steps is not None and self.states >= self.cfg.steps:
                self._halt.set()
                self._stop.set()

    def _decode(self, sample: zenoh.Sample) -> StateMsg | None:
        """The state, or None (counted and logged) if it breaks the contract."""
        try:
            return self._states_in.decode(sample.payload.to_bytes())
        except DecodeError as exc:
            self.rejected.add(exc)
            self._rlog.warning(exc.reason, "rejected state: %s", exc)
            return None

    def _superseded(self, msg: StateMsg, now_ns: int) -> bool:
        """Skip a state that queued up behind a slow step and is already a period old: the
        robot has sent a newer one, which is behind it in the queue, and answers this one
        only as stale (counted in :attr:`superseded`). This is libfranka's rule: its
        ``receiveRobotState`` drains the socket and answers the newest state only. Without
        it, a controller slowed for ~40 ms (soak o) answered 38 queued states in order, each
        2-7 ms late, and the robot tripped its 20-miss reflex.

        A state counts as queued when its callback began within :data:`BACK_TO_BACK_PERIODS`
        of the previous one's end (one that came later than that is the newest there is:
        never skipped). Its age is ``now − t_send`` minus the lowest such lag seen (the
        transport's floor, which also absorbs the offset of a robot clock on another host;
        it follows a clock that drifts up with a ~1000-state time constant): over one
        period, the robot's window for it has closed. Lock-step skips nothing: its robot
        sends a state only after our last command reached it, so a state that is queued
        (back within less than a period of our step's end) is less than a period old.
        """
        lag = now_ns - msg.t_send_ns
        floor = self._lag_floor_ns
        if lag < floor:
            self._lag_floor_ns = floor = lag
        else:
            self._lag_floor_ns = floor + ((lag - floor) >> 10)
        if (
            not self.cfg.skip_superseded
            or self._first
            or self.stale
            or now_ns - self._step_end_ns > BACK_TO_BACK_PERIODS * self._period_ns
            or lag - floor <= self._period_ns
            or msg.seq <= self._last_seq
        ):
            return False
        self.superseded += 1
        return True

    def _repeated(self, msg: StateMsg, now_ns: int) -> bool:
        """The robot sent the state again (lock-step: it still waits for our answer) or the
        network duplicated it: the same answer again, nothing recomputed."""
        if msg.seq != self._last_seq or self._last_cmd is None or self._cmd_pub is None:
            return False
        self.repeated += 1
        self.stale = False
        self._last_rx_ns = now_ns
        self._cmd_pub.put(self._last_cmd)
        return True

    def _reordered(self, msg: StateMsg) -> bool:
        """Overtaken by a newer state: its command could only arrive stale, and its older time
        would look like a scenario restart (dropped, counted)."""
        if msg.seq >= self._last_seq or self.stale:
            return False
        self.out_of_order += 1
        self._rlog.warning(
            "order", "dropped state %d: older than state %d (reordered)", msg.seq, self._last_seq
        )
        return True

    def _controller_for(self, st: RobotState) -> Controller:
        """The controller to run on ``st``: the active one, switched if asked, restarted on
        the moving robot after the first state, a stale robot, a time jump back (scenario
        restart), the end of a safe stop, or a switch."""
        restart = (
            self._first
            or self.stale
            or st.time_s < self._last_time
            or (self._last_mode in _SAFE_STOP and st.mode not in _SAFE_STOP)  # recovered
        )
        if self._pending_switch:
            self.active, self._pending_switch = self._pending_switch, ""
            restart = True
        ctrl = self.controller
        if restart:
            self._restart(ctrl, st)
        return ctrl

    def _restart(self, ctrl: Controller, st: RobotState) -> None:
        """Reset ``ctrl`` on the robot's current state (no torque jump), and re-claim the
        lease where the robot may have lost it."""
        if not self._first:
            self.resets += 1
            log.info("restarting %s on the moving robot at t = %.3f s", ctrl.kind, st.time_s)
        self._lag_floor_ns = _NO_FLOOR  # a robot back from stale may be another process, or host
        ctrl.reset(
            st.time_s,
            st.q_rad,
            st.dq_rad_per_s,
            st.tau_cmd_Nm,
            align_reference=self.cfg.align_first if self._first else True,
        )
        if self.stale:
            log.info("robot %r is back", self.cfg.robot_id)
            self._reclaim.set()  # a new robot process has a free lease
        elif self._last_mode in _SAFE_STOP:
            self._reclaim.set()  # the lease may have lapsed during a long safe stop
        self._first = False
        self.stale = False

    def _publish_command(self, tau: np.ndarray, state_seq: int) -> bool:
        """Put the command answering state ``state_seq``; False if the node is shutting down."""
        pub, enc = self._cmd_pub, self._encoder
        if pub is None or enc is None:
            return False
        payload = enc.encode(tau, state_seq, self._cmd_seq)
        pub.put(payload)
        self._last_cmd = payload
        self._cmd_seq += 1
        return True

    def run(self) -> int:
        """Serve until stopped (or ``steps`` states); returns the number of states served.

        The control steps run in the state callback; this thread watches for a silent
        robot (stale after ``stale_after_ms``) and for the stop request.

        Raises:
            NotConnected: :meth:`connect` and :meth:`use` were not called first.
            LeaseRefused: another controller took the lease while the robot was away.
        """
        meta = self._meta()
        if not self.controllers:
            raise NotConnected("call use() first: no controller installed")
        cfg = self.cfg
        self._dof = meta.dof
        s = self.session
        self._encoder = CommandEncoder(cfg.controller_id, meta.dof)
        self._states_in = StateDecoder(meta.robot_id, meta.dof)
        self._period_ns = meta.period_ns
        self._tele_every = telemetry_every(meta.period_s, cfg.telemetry_hz)
        # real time first, then the state subscription: entering the scope locks memory,
        # which stalls every thread for up to ~100 ms here (mlockall faults the heap in);
        # after the first command the robot counts misses, so that stall must come before it
        with RealtimeScope(cfg.rt, "controller", log):
            self._cmd_pub = s.declare_publisher(
                self.keys.command,
                express=True,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME,
            )
            self._tele_pub = s.declare_publisher(self.keys.telemetry)
            ctl = s.declare_queryable(self.keys.control, self._on_control)
            # indirect=False: the step runs on Zenoh's network thread, no hand-off to another
            sub = s.declare_subscriber(
                self.keys.state, zenoh.handlers.Callback(self._on_state, indirect=False)
            )
            try:
                self._watch()
            finally:
                self._end_motion()
                sub.undeclare()
                with self._step_lock:  # let a running step finish before the publishers go
                    ctl.undeclare()
                    pubs = (self._tele_pub, self._cmd_pub)
                    self._tele_pub = None
                    self._cmd_pub = None
                    for p in pubs:
                        p.undeclare()
        if self._lost is not None:
            raise self._lost
        return self.states

    def _end_motion(self) -> None:
        """Give the lease back while states are still answered, then answer no more.

        Called inside the real-time scope, before leaving it: leaving it takes the threads
        out of SCHED_FIFO, unlocks memory and stops the idle pollers, and on a loaded machine
        that took ~10-20 ms in which the answers came late or were dropped by the transport
        (the robot counted a 20-miss reflex at every stop; a recorder missed the last ~8
        commands). After the release the robot is idle and counts nothing; a command in
        flight meanwhile is counted as stale (:data:`robot_runtime.lease.RELEASE_GRACE_NS`)."""
        self.release()
        self._halt.set()

    def _watch(self) -> None:
        """Until stopped: mark a silent robot stale, and re-claim the lease when a step asks
        (the claim is a query: never on the callback thread)."""
        limit = int(self.cfg.stale_after_ms * 1e6)
        claimer: threading.Thread | None = None
        while not self._stop.wait(0.005):
            last = self._last_rx_ns
            if last and not self.stale and time.monotonic_ns() - last > limit:
                self.stale = True
                self.stale_events += 1
                log.warning(
                    "robot %r stale: no state for %.0f ms; will restart on its return",
                    self.cfg.robot_id,
                    (time.monotonic_ns() - last) * 1e-6,
                )
            if self._reclaim.is_set() and claimer is None:
                claimer = threading.Thread(target=self._claim_again, name="reclaim", daemon=True)
                claimer.start()
            if claimer is not None and not claimer.is_alive():
                claimer = None
                if self._lost is not None:
                    return

    def _claim_again(self) -> None:
        """After the robot was stale: claim the lease again (a restarted robot process
        starts with a free lease; the same one keeps ours and says ok). Keeps the refusal
        in ``_lost`` if another controller took it meanwhile (:meth:`run` then ends)."""
        self._reclaim.clear()
        try:
            self.claim()
        except LeaseRefused as exc:
            log.error("%s", exc)
            self._lost = exc
        except (RobotUnavailable, zenoh.ZError) as exc:
            log.warning("%s; trying again", exc)
            time.sleep(0.1)
            self._reclaim.set()

    def _telemetry(self, msg: StateMsg, ctrl: Controller) -> TelemetryMsg:
        """Copies of the controller's signals at this state."""
        self._telemetry_seq += 1
        st = msg.state
        return telemetry_of(ctrl, self.cfg.controller_id, self._telemetry_seq, st.tick, st.time_s)
