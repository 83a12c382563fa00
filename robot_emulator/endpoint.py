"""The robot side of the Zenoh interface, shared by the emulators and the FR3 bridge.

Publishes ``state`` and ``health``, receives ``command`` (checked: schema, dof, finite,
lease, seq), serves ``meta`` and ``control``, and holds the robot's liveliness token.
Deadline markers: the realtime loop arms a timer that puts a session-local marker on the
command key at the deadline, so the loop can block in ``recv()`` (the fastest wake-up)
and still return when the deadline passes.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from dataclasses import dataclass, field

import zenoh

from rabic_contract.codec import (
    StateEncoder,
    decode_command,
    decode_control,
    encode_control_reply,
    encode_health,
    encode_meta,
)
from rabic_contract.errors import DecodeError, RabicError
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import (
    VERB_CLAIM,
    VERB_ESTOP,
    VERB_RECOVER,
    VERB_RELEASE,
    VERB_RESTART_SCENARIO,
    CommandMsg,
    ControlMsg,
    ControlReply,
    HealthMsg,
    MetaMsg,
)
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import RobotMeta, RobotState
from robot_emulator.deadline import DeadlineMonitor
from robot_emulator.lease import CommandLease

log = logging.getLogger("rabic.robot")

_MARKER = b"\x00"  # never a valid msgpack map: cannot collide with a command
_STOP = b"\x01"
_U64 = struct.Struct("<Q")

ROBOT_VERBS = (VERB_ESTOP, VERB_RECOVER, VERB_CLAIM, VERB_RELEASE, VERB_RESTART_SCENARIO)


class Stopped(RabicError):
    """The endpoint was asked to stop while waiting."""


@dataclass
class ControlFlags:
    """Requests from the control key, taken by the loop at the next tick."""

    estop: bool = False
    recover: bool = False
    restart: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)

    def take(self) -> tuple[bool, bool, bool]:
        """Return and clear (estop, recover, restart)."""
        with self.lock:
            out = (self.estop, self.recover, self.restart)
            self.estop = self.recover = self.restart = False
        return out


class DeadlineTimer:
    """A thread that puts a deadline marker on the command key when an armed deadline passes."""

    def __init__(self, publisher: zenoh.Publisher) -> None:
        self._pub = publisher
        self._event = threading.Event()
        self._armed_seq = -1
        self._deadline_ns = 0
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="deadline-timer", daemon=True)
        self._thread.start()

    def arm(self, seq: int, deadline_ns: int) -> None:
        """Fire a marker for state ``seq`` at ``deadline_ns`` (monotonic) unless disarmed."""
        self._armed_seq = seq
        self._deadline_ns = deadline_ns
        self._event.set()

    def disarm(self) -> None:
        """The command arrived: no marker needed."""
        self._armed_seq = -1

    def _run(self) -> None:
        while not self._stop:
            self._event.wait()
            self._event.clear()
            seq, deadline = self._armed_seq, self._deadline_ns
            if seq < 0:
                continue
            remaining = deadline - time.monotonic_ns()
            if remaining > 60_000:
                time.sleep((remaining - 50_000) * 1e-9)
            while time.monotonic_ns() < deadline:
                time.sleep(0)
            if self._armed_seq == seq and not self._stop:
                self._pub.put(_MARKER + _U64.pack(seq))

    def close(self) -> None:
        """Stop the thread."""
        self._stop = True
        self._event.set()
        self._thread.join(timeout=1.0)


class RobotEndpoint:
    """Zenoh publishers, subscribers and queryables of one robot."""

    def __init__(self, session: zenoh.Session, meta: RobotMeta, lease: CommandLease) -> None:
        self.session = session
        self.meta = meta
        self.keys = RobotKeys.for_robot(meta.robot_id)
        self.lease = lease
        self.flags = ControlFlags()
        self.monitor = DeadlineMonitor()
        self._rlog = RateLimitedLog(log)
        self._encoder = StateEncoder(meta.robot_id, meta.dof)
        self._meta_bytes = encode_meta(MetaMsg(seq=0, t_send_ns=time.monotonic_ns(), meta=meta))
        self._reply_seq = 0
        self._health_seq = 0
        k = self.keys
        self._state_pub = session.declare_publisher(
            k.state,
            express=True,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
        )
        self._health_pub = session.declare_publisher(k.health)
        self._local_pub = session.declare_publisher(
            k.command,
            express=True,
            priority=zenoh.Priority.REAL_TIME,
            allowed_destination=zenoh.Locality.SESSION_LOCAL,
        )
        self._cmd_sub = session.declare_subscriber(k.command, zenoh.handlers.FifoChannel(4096))
        self._meta_q = session.declare_queryable(k.meta, self._on_meta)
        self._ctl_q = session.declare_queryable(k.control, self._on_control_query)
        self._ctl_sub = session.declare_subscriber(k.control, self._on_control_put)
        self._token = session.liveliness().declare_token(k.alive)
        self.timer = DeadlineTimer(self._local_pub)

    # --- state and health -------------------------------------------------------------
    def publish_state(self, state: RobotState, seq: int) -> int:
        """Publish ``state`` as message ``seq``; returns the send time [ns]."""
        t_send = time.monotonic_ns()
        self._state_pub.put(self._encoder.encode(state, seq, t_send))
        return t_send

    def health(self, tick: int, mode: str) -> HealthMsg:
        """The current health figures."""
        self._health_seq += 1
        return self.monitor.health(
            self.meta.robot_id, self._health_seq, time.monotonic_ns(), tick, mode, self.lease.holder
        )

    def publish_health(self, msg: HealthMsg) -> None:
        """Publish a health message."""
        self._health_pub.put(encode_health(msg))

    # --- commands ---------------------------------------------------------------------
    def _check(self, payload: bytes, seq: int, t_rx: int) -> CommandMsg | None:
        """Validate a received command against state ``seq``; count and drop bad ones."""
        mon = self.monitor
        try:
            cmd = decode_command(payload, self.meta.dof)
        except DecodeError as exc:
            mon.rejected.add(exc)
            self._rlog.warning(exc.reason, "rejected command: %s", exc)
            return None
        if not self.lease.accepts(cmd.controller_id, t_rx):
            mon.rejected.add("lease")
            self._rlog.warning(
                "lease",
                "rejected command from %r: the lease is held by %r",
                cmd.controller_id,
                self.lease.holder or "nobody (claim it on the control key)",
            )
            return None
        if cmd.state_seq < seq:
            mon.stale += 1
            return None
        if cmd.state_seq > seq:
            mon.rejected.add("range")
            self._rlog.warning("future", "rejected command for state %d (now %d)", cmd.state_seq, seq)
            return None
        return cmd

    def wait_command(self, seq: int) -> tuple[CommandMsg, int] | None:
        """Block until the command answering state ``seq`` arrives (returns it and its
        receive time [ns]) or its deadline marker does (returns None).

        Raises:
            Stopped: :meth:`stop` was called.
        """
        sub = self._cmd_sub
        while True:
            payload = sub.recv().payload.to_bytes()
            t_rx = time.monotonic_ns()
            head = payload[:1]
            if head == _MARKER:
                if _U64.unpack_from(payload, 1)[0] >= seq:
                    return None
                continue
            if head == _STOP:
                raise Stopped("stop requested")
            cmd = self._check(payload, seq, t_rx)
            if cmd is not None:
                return cmd, t_rx

    def poll_command(self, seq: int) -> tuple[CommandMsg, int] | None:
        """Non-blocking: the command answering state ``seq`` if it has arrived."""
        sub = self._cmd_sub
        found: tuple[CommandMsg, int] | None = None
        while True:
            sample = sub.try_recv()
            if sample is None:
                return found
            payload = sample.payload.to_bytes()
            if payload[:1] in (_MARKER, _STOP):
                continue
            t_rx = time.monotonic_ns()
            cmd = self._check(payload, seq, t_rx)
            if cmd is not None:
                found = (cmd, t_rx)

    def drain(self) -> None:
        """Drop queued commands (safe stop: nothing is applied)."""
        sub = self._cmd_sub
        while sub.try_recv() is not None:
            pass

    def stop(self) -> None:
        """Wake a blocked :meth:`wait_command` with :class:`Stopped`."""
        self._local_pub.put(_STOP)

    # --- meta and control -------------------------------------------------------------
    def _on_meta(self, query: zenoh.Query) -> None:
        query.reply(self.keys.meta, self._meta_bytes)

    def _handle(self, msg: ControlMsg) -> ControlReply | None:
        verb = msg.verb
        ok, reason = True, ""
        if verb == VERB_ESTOP:
            with self.flags.lock:
                self.flags.estop = True
        elif verb == VERB_RECOVER:
            with self.flags.lock:
                self.flags.recover = True
        elif verb == VERB_RESTART_SCENARIO:
            with self.flags.lock:
                self.flags.restart = True
        elif verb == VERB_CLAIM:
            ok, holder = self.lease.claim(msg.sender_id)
            if not ok:
                reason = "lease_held"
                log.warning("refused lease to %r: held by %r", msg.sender_id, holder)
            else:
                log.info("lease claimed by %r", msg.sender_id)
        elif verb == VERB_RELEASE:
            ok = self.lease.release(msg.sender_id)
            reason = "" if ok else "not_holder"
            if ok:
                log.info("lease released by %r", msg.sender_id)
        else:
            return None  # not a robot verb (e.g. switch_controller): the controller answers
        if verb in (VERB_ESTOP, VERB_RECOVER, VERB_RESTART_SCENARIO):
            log.info("control %s from %r", verb, msg.sender_id)
        self._reply_seq += 1
        return ControlReply(
            responder_id=self.meta.robot_id,
            seq=self._reply_seq,
            t_send_ns=time.monotonic_ns(),
            request_seq=msg.seq,
            verb=verb,
            ok=ok,
            reason=reason,
            lease_holder=self.lease.holder,
        )

    def _decode_control(self, payload: bytes) -> ControlMsg | None:
        try:
            return decode_control(payload)
        except DecodeError as exc:
            self.monitor.rejected.add(exc)
            self._rlog.warning("control", "rejected control message: %s", exc)
            return None

    def _on_control_query(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        msg = self._decode_control(payload)
        if msg is None:
            return
        reply = self._handle(msg)
        if reply is not None:
            query.reply(self.keys.control, encode_control_reply(reply))

    def _on_control_put(self, sample: zenoh.Sample) -> None:
        msg = self._decode_control(sample.payload.to_bytes())
        if msg is not None:
            self._handle(msg)

    def close(self) -> None:
        """Undeclare everything (the session stays open; its owner closes it)."""
        self.timer.close()
        for entity in (self._ctl_sub, self._ctl_q, self._meta_q, self._cmd_sub, self._token):
            entity.undeclare()
        for pub in (self._local_pub, self._health_pub, self._state_pub):
            pub.undeclare()
