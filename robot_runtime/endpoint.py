"""The robot side of the Zenoh interface, shared by the emulators and the FR3 bridge.

Publishes ``state`` and ``health``, receives ``command`` (checked: schema, dof, finite,
lease, seq), serves ``meta`` and ``control``, and holds the robot's liveliness token.
Commands are handled in the subscriber's callback, on Zenoh's receiving thread: the
arrival time is taken there (no thread hand-off inside the measured round trip), the
command is checked and put into a one-command slot, and the loop thread, waiting on an
event with the deadline as timeout, takes it.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from rabic_contract.codec import (
    CommandDecoder,
    StateEncoder,
    decode_command,
    decode_control,
    encode_control_reply,
    encode_health,
    encode_meta,
)
from rabic_contract.errors import DecodeError, RabicError
from rabic_contract.keys import MONITOR_DECIMATION, RobotKeys
from rabic_contract.messages import (
    REJECT_FUTURE,
    REJECT_LEASE,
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
from robot_runtime.deadline import DeadlineMonitor
from robot_runtime.lease import CommandLease

log = logging.getLogger("rabic.robot")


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


class RobotEndpoint:
    """Zenoh publishers, subscribers and queryables of one robot."""

    def __init__(
        self, session: zenoh.Session, meta: RobotMeta, lease: CommandLease, *, miss_limit: int = 20
    ) -> None:
        self.session = session
        self.meta = meta
        self.keys = RobotKeys.for_robot(meta.robot_id)
        self.lease = lease
        self.flags = ControlFlags()
        self.monitor = DeadlineMonitor(miss_limit=miss_limit)
        self._rlog = RateLimitedLog(log)
        self._encoder = StateEncoder(meta.robot_id, meta.dof)
        self._commands_in: CommandDecoder | None = None  # the lease holder's (see _decode_command)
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
        # every MONITOR_DECIMATION-th state again, for viewers (ordinary priority, droppable)
        self._monitor_pub = session.declare_publisher(
            k.monitor, congestion_control=zenoh.CongestionControl.DROP
        )
        self._health_pub = session.declare_publisher(k.health)
        n = meta.dof
        self._lock = threading.Lock()
        self._event = threading.Event()
        self._newest = -1  # seq of the newest state published
        self._open = False  # whether its command may still arrive
        self._quiet = False  # safe stop / idle: commands are ignored, not counted
        self._slot_seq = -1  # seq answered by the command in the slot
        self._slot_tau = np.zeros(n)
        self._slot_rx_ns = 0
        self._stopped = False
        # indirect=False: the callback runs on Zenoh's network thread (the default hands each
        # sample to a separate Python thread first: one more wake-up inside the round trip)
        self._cmd_sub = session.declare_subscriber(
            k.command, zenoh.handlers.Callback(self._on_command, indirect=False)
        )
        self._meta_q = session.declare_queryable(k.meta, self._on_meta)
        self._ctl_q = session.declare_queryable(k.control, self._on_control_query)
        self._ctl_sub = session.declare_subscriber(k.control, self._on_control_put)
        self._token = session.liveliness().declare_token(k.alive)

    # --- state and health -------------------------------------------------------------
    def publish_state(self, state: RobotState, seq: int, *, quiet: bool = False) -> int:
        """Publish ``state`` as message ``seq`` and open its command window; returns the
        send time [ns]. ``quiet``: no command is taken for it and none is counted (a safe
        stop, or nobody holds the lease), from before it is sent."""
        payload = self._encoder.encode(state, seq, time.monotonic_ns())
        with self._lock:
            if seq != self._newest:
                self._newest = seq
                self._open = not quiet
                self._quiet = quiet
                self._event.clear()
        t_send = time.monotonic_ns()
        self._state_pub.put(payload)
        if seq % MONITOR_DECIMATION == 0:
            self._monitor_pub.put(payload)
        return t_send

    @property
    def last_state_seq(self) -> int:
        """``seq`` of the newest state published (-1: none yet)."""
        return self._newest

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
    def _on_command(self, sample: zenoh.Sample) -> None:
        """Check a command and fill the slot (runs on Zenoh's receiving thread)."""
        t_rx = time.monotonic_ns()
        mon = self.monitor
        try:
            cmd = self._decode_command(sample.payload.to_bytes())
        except DecodeError as exc:
            mon.rejected.add(exc)
            self._rlog.warning(exc.reason, "rejected command: %s", exc)
            return
        if not self.lease.accepts(cmd.controller_id, t_rx):
            if self.lease.just_released(cmd.controller_id, t_rx):
                with self._lock:  # commands of two links may arrive on two threads at once
                    mon.stale += 1  # in flight while its sender released the lease: late, not foreign
                return
            mon.rejected.add(REJECT_LEASE)
            self._rlog.warning(
                "lease",
                "rejected command from %r: the lease is held by %r",
                cmd.controller_id,
                self.lease.holder or "nobody (claim it on the control key)",
            )
            return
        with self._lock:
            if self._quiet:
                return
            newest = self._newest
            if cmd.state_seq > newest:
                mon.rejected.add(REJECT_FUTURE)
                self._rlog.warning(
                    "future", "rejected command for state %d (newest %d)", cmd.state_seq, newest
                )
                return
            if cmd.state_seq < newest or not self._open or self._slot_seq == newest:
                mon.stale += 1  # older state, too late, or a duplicate: never applied
                return
            self._slot_tau[:] = cmd.tau_Nm
            self._slot_seq = newest
            self._slot_rx_ns = t_rx
        self._event.set()

    def _decode_command(self, data: bytes) -> CommandMsg:
        """The command in ``data``, read with the lease holder's :class:`CommandDecoder`
        (made again when the holder changes; without a holder, the generic decoder).

        Raises:
            DecodeError: the payload does not match the contract.
        """
        holder = self.lease.holder
        dec = self._commands_in
        if dec is None or dec.controller_id != holder:
            if not holder:
                return decode_command(data, self.meta.dof)
            dec = self._commands_in = CommandDecoder(holder, self.meta.dof)
        return dec.decode(data)

    def wait_command(
        self, seq: int, deadline_ns: int | None, *, close: bool = True
    ) -> tuple[np.ndarray, int] | None:
        """Wait for the command answering state ``seq`` until ``deadline_ns`` (monotonic;
        None: no deadline). Returns (torque (slot buffer, copy to keep), arrival time [ns])
        or None when the deadline passed; with ``close`` the window then closes (a later
        command is stale: real time), without it the wait may simply be resumed (lock-step).

        Raises:
            Stopped: :meth:`stop` was called.
        """
        ev = self._event
        while True:
            with self._lock:
                if self._slot_seq == seq:
                    return self._slot_tau, self._slot_rx_ns
                if self._stopped:
                    raise Stopped("stop requested")
                timeout = None
                if deadline_ns is not None:
                    timeout = (deadline_ns - time.monotonic_ns()) * 1e-9
                    if timeout <= 0:
                        if close and seq == self._newest:
                            self._open = False
                        return None
                ev.clear()
            ev.wait(timeout)

    def poll_command(self, seq: int) -> tuple[np.ndarray, int] | None:
        """Non-blocking: the command answering state ``seq`` if it has arrived."""
        with self._lock:
            if self._slot_seq == seq:
                return self._slot_tau, self._slot_rx_ns
        return None

    def close_window(self, seq: int, *, quiet: bool = False) -> None:
        """No command for state ``seq`` is accepted from now on. ``quiet``: commands are
        ignored without being counted (safe stop, or nobody holds the lease)."""
        with self._lock:
            if seq == self._newest:
                self._open = False
                self._quiet = quiet

    def stop(self) -> None:
        """Wake a blocked :meth:`wait_command` with :class:`Stopped`."""
        with self._lock:
            self._stopped = True
        self._event.set()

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

    def _decode_control(self, payload: bytes) -> ControlMsg | DecodeError:
        try:
            return decode_control(payload)
        except DecodeError as exc:
            self.monitor.rejected.add(exc)
            self._rlog.warning("control", "rejected control message: %s", exc)
            return exc

    def _on_control_query(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        msg = self._decode_control(payload)
        if isinstance(msg, DecodeError):
            # the robot answers for the key (docs/protocol.md §6); the controller stays silent
            query.reply_err(f"rejected control message: {msg}")
            return
        reply = self._handle(msg)
        if reply is not None:
            query.reply(self.keys.control, encode_control_reply(reply))

    def _on_control_put(self, sample: zenoh.Sample) -> None:
        msg = self._decode_control(sample.payload.to_bytes())
        if not isinstance(msg, DecodeError):
            self._handle(msg)

    def close(self) -> None:
        """Undeclare everything (the session stays open; its owner closes it)."""
        for entity in (self._ctl_sub, self._ctl_q, self._meta_q, self._cmd_sub, self._token):
            entity.undeclare()
        for pub in (self._health_pub, self._state_pub, self._monitor_pub):
            pub.undeclare()
