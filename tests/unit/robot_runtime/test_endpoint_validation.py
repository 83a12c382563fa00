"""The robot side refuses bad commands: decode, lease, seq (stale, duplicate, future).

A real :class:`RobotEndpoint` on a Zenoh session with no network (no listener, no peer,
no scouting). Commands and control puts are handed to the endpoint's subscriber callbacks
directly (what Zenoh's receiving thread calls), so each step is deterministic; control
queries go through the session. The oracle for decode failures is the contract's own
decoder; the robot-level rules (lease, future, stale) are those of docs/protocol.md §5-§7.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import cast

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rabic_contract.codec import (
    REJECT_REASONS,
    decode_command,
    decode_control_reply,
    decode_health,
    encode_command,
    encode_control,
    encode_health,
)
from rabic_contract.errors import DecodeError
from rabic_contract.keys import MONITOR_DECIMATION
from rabic_contract.messages import (
    TAU_SANITY_NM,
    VERB_CLAIM,
    VERB_RELEASE,
    CommandMsg,
    ControlMsg,
)
from rabic_contract.robot import RobotMeta, RobotState
from robot_runtime.endpoint import RobotEndpoint
from robot_runtime.lease import RELEASE_GRACE_NS, CommandLease

DOF = 7
HOLDER = "ctl-holder"
OTHER = "ctl-other"
META = RobotMeta(
    robot_id="fr3",
    model="fr3",
    joint_names=tuple(f"j{i + 1}" for i in range(DOF)),
    tau_max_Nm=(87.0,) * 4 + (12.0,) * 3,
    tau_rate_max_Nm_per_s=(1000.0,) * DOF,
    q_min_rad=(-2.9,) * DOF,
    q_max_rad=(2.9,) * DOF,
    dq_max_rad_per_s=(2.6,) * DOF,
)
FUZZ = settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])


def _offline_session() -> zenoh.Session:
    conf = zenoh.Config()
    for key, value in (
        ("mode", '"peer"'),
        ("scouting/multicast/enabled", "false"),
        ("scouting/gossip/enabled", "false"),
        ("listen/endpoints", "[]"),
        ("connect/endpoints", "[]"),
    ):
        conf.insert_json5(key, value)
    return zenoh.open(conf)


@pytest.fixture(scope="module")
def session() -> Iterator[zenoh.Session]:
    s = _offline_session()
    try:
        yield s
    finally:
        s.close()  # type: ignore[no-untyped-call]


@dataclass(frozen=True)
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass(frozen=True)
class _Sample:
    """What the endpoint's callbacks read of a ``zenoh.Sample``."""

    payload: _Payload


def sample(payload: bytes) -> zenoh.Sample:
    return cast(zenoh.Sample, _Sample(_Payload(payload)))


@dataclass
class Robot:
    """An endpoint and the states it publishes."""

    ep: RobotEndpoint
    state: RobotState = field(default_factory=lambda: _state())
    seq: int = -1

    def publish(self) -> int:
        """Publish the next state; returns its seq (its command window opens)."""
        self.seq += 1
        self.ep.publish_state(self.state, self.seq)
        return self.seq

    def send(self, payload: bytes) -> None:
        """A command arrives (the command subscriber's callback)."""
        self.ep._on_command(sample(payload))

    def control(self, payload: bytes) -> None:
        """A control put arrives (the control subscriber's callback)."""
        self.ep._on_control_put(sample(payload))


def _state() -> RobotState:
    z = np.zeros(DOF)
    return RobotState(
        dof=DOF,
        tick=0,
        time_s=0.0,
        q_rad=z.copy(),
        dq_rad_per_s=z.copy(),
        tau_cmd_Nm=z.copy(),
        tau_measured_Nm=z.copy(),
        tau_ext_Nm=z.copy(),
        pose_ee=np.eye(4).reshape(-1, order="F"),
    )


@pytest.fixture
def robot(session: zenoh.Session) -> Iterator[Robot]:
    lease = CommandLease()
    ep = RobotEndpoint(session, META, lease)
    assert lease.claim(HOLDER)[0]
    try:
        yield Robot(ep)
    finally:
        ep.close()


def command(state_seq: int, tau: object = None, cid: str = HOLDER, seq: int = 0) -> bytes:
    t = np.full(DOF, 0.5) if tau is None else np.asarray(tau, dtype=np.float64)
    return encode_command(
        CommandMsg(controller_id=cid, seq=seq, t_send_ns=time.monotonic_ns(), state_seq=state_seq, tau_Nm=t)
    )


def counts(ep: RobotEndpoint) -> dict[str, int]:
    return {**ep.monitor.rejected.snapshot(), "stale": ep.monitor.stale}


# ---------------------------------------------------------------- one rule at a time


def test_command_for_the_newest_state_is_taken(robot: Robot) -> None:
    s = robot.publish()
    robot.send(command(s, np.arange(DOF, dtype=float)))
    got = robot.ep.poll_command(s)
    assert got is not None
    assert got[0].tolist() == list(range(DOF))
    assert counts(robot.ep) == {"stale": 0}


def test_duplicate_is_stale_and_the_first_one_counts(robot: Robot) -> None:
    s = robot.publish()
    robot.send(command(s, np.full(DOF, 1.0)))
    robot.send(command(s, np.full(DOF, 2.0)))  # a second command for the same state
    robot.send(command(s, np.full(DOF, 1.0)))  # the same bytes again
    got = robot.ep.poll_command(s)
    assert got is not None and got[0].tolist() == [1.0] * DOF
    assert counts(robot.ep) == {"stale": 2}


def test_command_for_an_older_state_is_never_applied(robot: Robot) -> None:
    robot.publish()
    robot.publish()
    s = robot.publish()
    for old in (s - 1, s - 2, 0):
        robot.send(command(old, np.full(DOF, 9.0)))
    assert robot.ep.poll_command(s) is None
    assert robot.ep.wait_command(s, time.monotonic_ns()) is None  # the deadline has passed
    assert counts(robot.ep) == {"stale": 3}


def test_command_after_the_deadline_is_stale(robot: Robot) -> None:
    s = robot.publish()
    assert robot.ep.wait_command(s, time.monotonic_ns() - 1) is None  # window closes
    robot.send(command(s))
    assert robot.ep.poll_command(s) is None
    assert counts(robot.ep) == {"stale": 1}


def test_command_for_a_state_not_sent_yet_is_future(robot: Robot) -> None:
    s = robot.publish()
    robot.send(command(s + 1))
    robot.send(command(s + 10**9))
    assert robot.ep.poll_command(s) is None and robot.ep.poll_command(s + 1) is None
    assert counts(robot.ep) == {"future": 2, "stale": 0}


def test_command_from_a_non_holder_is_lease(robot: Robot) -> None:
    s = robot.publish()
    robot.send(command(s, cid=OTHER))
    assert robot.ep.poll_command(s) is None
    robot.ep.lease.release(HOLDER, time.monotonic_ns() - RELEASE_GRACE_NS)
    robot.send(command(s, cid=HOLDER))  # nobody holds it now, and for longer than the grace
    assert robot.ep.poll_command(s) is None
    assert counts(robot.ep) == {"lease": 2, "stale": 0}


def test_command_in_flight_at_its_senders_release_is_stale(robot: Robot) -> None:
    s = robot.publish()
    robot.ep.lease.release(HOLDER)  # a controller gives the lease back while answering states
    robot.send(command(s, cid=HOLDER))  # its answer to the last state arrives after that
    robot.send(command(s, cid=OTHER))  # not the one that released: an intruder
    assert robot.ep.poll_command(s) is None
    assert counts(robot.ep) == {"lease": 1, "stale": 1}


def test_commands_in_a_safe_stop_are_ignored_not_counted(robot: Robot) -> None:
    robot.publish()
    s = robot.publish()
    robot.ep.close_window(s, quiet=True)
    robot.send(command(s))
    robot.send(command(s - 1))
    assert robot.ep.poll_command(s) is None
    assert counts(robot.ep) == {"stale": 0}


def test_a_state_published_in_a_safe_stop_takes_and_counts_nothing(robot: Robot) -> None:
    robot.publish()
    robot.seq += 1
    s = robot.seq
    robot.ep.publish_state(robot.state, s, quiet=True)  # reflex: quiet from the start
    robot.send(command(s - 1))  # the late answer to the state before
    robot.send(command(s))
    assert robot.ep.poll_command(s) is None
    assert counts(robot.ep) == {"stale": 0}


@pytest.mark.parametrize(
    ("name", "payload", "reason"),
    [
        ("random bytes", b"\x93\x01\xff\x00garbage", "malformed"),
        ("empty", b"", "malformed"),
        ("truncated", command(0)[:-5], "malformed"),
        ("trailing bytes", command(0) + b"\x00", "malformed"),
        ("not a map", msgpack.packb([1, 2, 3]), "malformed"),
        ("version 2", command(0).replace(b"\xa1v\x01", b"\xa1v\x02", 1), "version"),
        ("a state", msgpack.packb({"v": 1, "kind": "state", "seq": 1}), "kind"),
        ("missing tau", msgpack.packb({"v": 1, "kind": "command", "seq": 0, "t_send_ns": 0}), "missing"),
        ("tau as a list", None, "type"),
        ("6 joints", command(0, np.zeros(DOF - 1)), "dof"),
        ("NaN", command(0, [math.nan] + [0.0] * (DOF - 1)), "non_finite"),
        ("inf", command(0, [0.0] * (DOF - 1) + [-math.inf]), "non_finite"),
        ("absurd torque", command(0, [0.0, 2 * TAU_SANITY_NM] + [0.0] * (DOF - 2)), "range"),
        ("empty id", command(0, cid=""), "range"),
    ],
)
def test_undecodable_commands_are_counted_by_reason(
    robot: Robot, name: str, payload: bytes | None, reason: str
) -> None:
    if payload is None:
        m = msgpack.unpackb(command(0))
        m["tau_Nm"] = [0.0] * DOF
        payload = msgpack.packb(m)
    s = robot.publish()
    robot.send(payload)
    assert robot.ep.poll_command(s) is None, name
    assert counts(robot.ep) == {reason: 1, "stale": 0}, name


def test_health_carries_the_counters(robot: Robot) -> None:
    s = robot.publish()
    robot.send(b"\xc1")
    robot.send(command(s + 1))
    robot.send(command(s, cid=OTHER))
    robot.send(command(s))
    robot.send(command(s))
    h = decode_health(encode_health(robot.ep.health(tick=s, mode="move")))
    assert h.rejected == {"malformed": 1, "future": 1, "lease": 1}
    assert h.stale == 1
    assert h.lease_holder == HOLDER


def test_bad_input_logs_are_rate_limited(robot: Robot, caplog: pytest.LogCaptureFixture) -> None:
    s = robot.publish()
    with caplog.at_level(logging.WARNING, logger="rabic.robot"):
        for _ in range(500):
            robot.send(b"\xc1")
            robot.send(command(s + 1))
            robot.send(command(s, cid=OTHER))
    assert counts(robot.ep) == {"malformed": 500, "future": 500, "lease": 500, "stale": 0}
    lines = [r for r in caplog.records if r.name == "rabic.robot"]
    assert len(lines) <= 6, [r.getMessage() for r in lines]  # one per reason per second


# ---------------------------------------------------------------- the lease on the control key


def _control(robot: Robot, sender: str, verb: str) -> tuple[bool, str, str]:
    msg = ControlMsg(sender_id=sender, seq=7, t_send_ns=time.monotonic_ns(), verb=verb)
    replies = list(robot.ep.session.get(robot.ep.keys.control, payload=encode_control(msg), timeout=1.0))
    assert len(replies) == 1 and replies[0].ok is not None
    r = decode_control_reply(replies[0].ok.payload.to_bytes())
    return r.ok, r.reason, r.lease_holder


def test_single_writer_lease(robot: Robot) -> None:
    assert _control(robot, HOLDER, VERB_CLAIM) == (True, "", HOLDER)  # again: fine
    assert _control(robot, OTHER, VERB_CLAIM) == (False, "lease_held", HOLDER)
    assert _control(robot, OTHER, VERB_RELEASE) == (False, "not_holder", HOLDER)
    s = robot.publish()
    robot.send(command(s, cid=OTHER))
    assert robot.ep.poll_command(s) is None
    assert _control(robot, HOLDER, VERB_RELEASE) == (True, "", "")
    assert _control(robot, OTHER, VERB_CLAIM) == (True, "", OTHER)
    robot.send(command(s, np.full(DOF, 3.0), cid=OTHER))
    got = robot.ep.poll_command(s)
    assert got is not None and got[0].tolist() == [3.0] * DOF
    assert counts(robot.ep) == {"lease": 1, "stale": 0}


def test_lease_lapses_after_the_holder_is_silent() -> None:
    lease = CommandLease(timeout_ns=1_000_000_000)
    assert lease.claim("a", now_ns=0) == (True, "a")
    assert lease.claim("b", now_ns=999_999_999) == (False, "a")
    assert lease.accepts("a", now_ns=500_000_000)  # a command refreshes it
    assert lease.claim("b", now_ns=1_400_000_000) == (False, "a")
    assert lease.expire(1_499_999_999) == ""
    assert lease.expire(1_500_000_000) == "a"
    assert lease.claim("b", now_ns=1_500_000_001) == (True, "b")
    assert not lease.accepts("a", now_ns=1_500_000_002)


def test_garbage_on_the_control_key_is_counted(robot: Robot) -> None:
    robot.control(b"\x00\x01")
    robot.control(msgpack.packb({"v": 1, "kind": "control", "seq": 1, "t_send_ns": 1, "sender_id": "x"}))
    bad_verb = {"v": 1, "kind": "control", "seq": 1, "t_send_ns": 1, "sender_id": "x", "verb": "explode"}
    robot.control(msgpack.packb(bad_verb))
    assert robot.ep.lease.holder == HOLDER
    assert robot.ep.flags.take() == (False, False, False)
    assert robot.ep.monitor.rejected.snapshot() == {"malformed": 1, "missing": 1, "range": 1}


# ---------------------------------------------------------------- any interleaving


def _bad_payloads() -> st.SearchStrategy[bytes]:
    good = msgpack.unpackb(command(0))
    values = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**63), 2**64 - 1),
        st.floats(),
        st.text(max_size=6),
        st.binary(max_size=80),
    )
    tampered = st.builds(
        lambda key, value: msgpack.packb({**good, key: value}), st.sampled_from(sorted(good)), values
    )
    return st.one_of(st.binary(max_size=200), tampered)


OPS = st.one_of(
    st.tuples(st.just("state")),
    st.tuples(st.just("deadline")),
    st.tuples(st.just("quiet")),
    st.tuples(
        st.just("cmd"),
        st.integers(-3, 2),  # state_seq relative to the newest state
        st.sampled_from([HOLDER, HOLDER, HOLDER, OTHER]),
        st.sampled_from(["ok", "ok", "nan", "absurd", "dof"]),
    ),
    st.tuples(st.just("bad"), _bad_payloads()),
)


@FUZZ
@given(ops=st.lists(OPS, min_size=1, max_size=60))
def test_any_interleaving_applies_only_commands_for_the_newest_state(
    session: zenoh.Session, ops: list[tuple[object, ...]]
) -> None:
    """Model-based: the counters follow the rules, and the slot only ever holds the first
    valid holder command for the newest open state."""
    lease = CommandLease()
    ep = RobotEndpoint(session, META, lease)
    lease.claim(HOLDER)
    expected: dict[str, int] = {"stale": 0}
    newest, is_open, quiet, taken = -1, False, False, None
    tau_of = {"ok": 0.25, "nan": math.nan, "absurd": 3 * TAU_SANITY_NM}
    try:
        for n, op in enumerate(ops):
            if op[0] == "state":
                newest += 1
                ep.publish_state(_state(), newest)
                is_open, quiet, taken = True, False, None
            elif op[0] == "deadline" and newest >= 0:
                got = ep.wait_command(newest, time.monotonic_ns() - 1)
                assert (got[0].tolist() if got is not None else None) == taken
                if taken is None:
                    is_open = False
            elif op[0] == "quiet" and newest >= 0:
                ep.close_window(newest, quiet=True)
                is_open, quiet = False, True
            elif op[0] in ("cmd", "bad"):
                if op[0] == "cmd":
                    _, rel, cid, how = op
                    assert isinstance(rel, int) and isinstance(cid, str)
                    size = DOF - 1 if how == "dof" else DOF
                    value = float(n) if how in ("ok", "dof") else tau_of[str(how)]
                    payload = command(max(0, newest + rel), np.full(size, value), cid=cid, seq=n)
                else:
                    payload = op[1]  # type: ignore[assignment]
                try:
                    cmd = decode_command(payload, DOF)
                except DecodeError as exc:
                    expected[exc.reason] = expected.get(exc.reason, 0) + 1
                else:
                    if cmd.controller_id != HOLDER:
                        expected["lease"] = expected.get("lease", 0) + 1
                    elif quiet:
                        pass
                    elif cmd.state_seq > newest:
                        expected["future"] = expected.get("future", 0) + 1
                    elif cmd.state_seq < newest or not is_open or taken is not None:
                        expected["stale"] += 1
                    else:
                        taken = cmd.tau_Nm.tolist()
                ep._on_command(sample(payload))
            assert counts(ep) == expected
            assert set(expected) <= {*REJECT_REASONS, "lease", "future", "stale"}
            if newest >= 0:
                got = ep.poll_command(newest)
                assert (got[0].tolist() if got is not None else None) == taken
    finally:
        ep.close()


def test_every_twentieth_state_is_copied_to_monitor(session: zenoh.Session, robot: Robot) -> None:
    n = 3 * MONITOR_DECIMATION  # seq 0 .. 59
    got: dict[str, list[bytes]] = {"state": [], "monitor": []}
    done = {"state": threading.Event(), "monitor": threading.Event()}

    def collect(key: str, expected: int) -> Callable[[zenoh.Sample], None]:
        def on_sample(s: zenoh.Sample) -> None:
            got[key].append(s.payload.to_bytes())
            if len(got[key]) == expected:
                done[key].set()

        return on_sample

    subs = [
        session.declare_subscriber(robot.ep.keys.state, collect("state", n)),
        session.declare_subscriber(robot.ep.keys.monitor, collect("monitor", 3)),
    ]
    try:
        for _ in range(n):
            robot.publish()
        assert done["state"].wait(5.0) and done["monitor"].wait(5.0)
    finally:
        for sub in subs:
            sub.undeclare()
    assert robot.ep.keys.monitor == "rabic/fr3/monitor"
    states = got["state"]  # byte for byte the states with seq 0, 20, 40
    assert got["monitor"] == [states[0], states[MONITOR_DECIMATION], states[2 * MONITOR_DECIMATION]]
