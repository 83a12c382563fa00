# mypy: disallow-untyped-calls=False
"""Bad input refused, with real processes: a fuzzing publisher on the robot's real keys,
and a second controller against the single-writer lease.

The live fuzz test runs the same lock-step exchange twice (deterministic: the same
commands give the same states to the last bit), once clean and once while this process
publishes thousands of bad messages on ``rabic/fr3/command`` and ``rabic/fr3/control``:
the robot's trajectory must be bit-identical, the processes must survive, the emulator's
``rejected`` counters must equal, reason by reason, what the contract's own decoders say
about each message sent (plus the robot-level ``lease`` and ``future``), and its log must
stay rate-limited. Messages that could legitimately steer the robot (a valid command from
the lease holder for the current state, a valid ``estop``/``recover``/...) are not bad
input and are not sent: keeping them out is the job of access control (deploy/).
"""

from __future__ import annotations

import json
import math
import random
import re
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh

from rabic_contract.codec import (
    decode_command,
    decode_control,
    decode_control_reply,
    decode_health,
    encode_command,
    encode_control,
)
from rabic_contract.errors import DecodeError
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import TAU_SANITY_NM, VERB_CLAIM, VERB_RELEASE, CommandMsg, ControlMsg
from rabic_contract.zenoh_config import ZenohOptions, open_session
from tests.integration.conftest import Collector, Proc, free_port, wait_for

pytestmark = pytest.mark.integration

KEYS = RobotKeys.for_robot("fr3")
HOLDER = "rabic@fr3"
DOF = 7
STEPS = 5000
FUZZ_SEQ = 10**12  # command seq of the fuzzer's own commands (the controller's are small)
Spawn = Callable[..., Proc]


# ---------------------------------------------------------------- the fuzzer


def _cmd(state_seq: int, tau: Any = None, cid: str = HOLDER, seq: int = FUZZ_SEQ) -> bytes:
    t = np.full(DOF, 0.1) if tau is None else np.asarray(tau, dtype=np.float64)
    return encode_command(
        CommandMsg(controller_id=cid, seq=seq, t_send_ns=time.monotonic_ns(), state_seq=state_seq, tau_Nm=t)
    )


def _tampered(rng: random.Random, kind: str, newest: int) -> bytes:
    """One bad command payload of the given kind (``newest``: a state seq seen lately)."""
    good = msgpack.unpackb(_cmd(newest))
    if kind == "random_bytes":
        return rng.randbytes(rng.randint(0, 300))
    if kind == "truncated":
        data = _cmd(newest)
        return data[: rng.randint(0, len(data) - 1)]
    if kind == "trailing_bytes":
        return _cmd(newest) + rng.randbytes(rng.randint(1, 8))
    if kind == "not_a_map":
        return bytes(msgpack.packb(rng.choice([[1, 2], 3, "command", None, 1.5])))
    if kind == "wrong_version":
        good["v"] = rng.choice([0, 2, 99, -1])
    elif kind == "wrong_kind":
        good["kind"] = rng.choice(["state", "telemetry", "Command", ""])
    elif kind == "missing_field":
        del good[rng.choice(["seq", "t_send_ns", "controller_id", "state_seq", "tau_Nm"])]
    elif kind == "wrong_type":
        key = rng.choice(["seq", "state_seq", "controller_id", "tau_Nm"])
        good[key] = (
            rng.choice([[0.0] * DOF, "x", 1.5, True, None])
            if key == "tau_Nm"
            else rng.choice(["1", 1.5, None])
        )
    elif kind == "wrong_dof":
        good["tau_Nm"] = bytes(8 * rng.choice([0, 1, 6, 8, 9, 14]))
    elif kind == "nan":
        tau = np.full(DOF, 0.1)
        tau[rng.randrange(DOF)] = math.nan
        good["tau_Nm"] = tau.tobytes()
    elif kind == "inf":
        tau = np.full(DOF, 0.1)
        tau[rng.randrange(DOF)] = rng.choice([math.inf, -math.inf])
        good["tau_Nm"] = tau.tobytes()
    elif kind == "absurd_torque":
        tau = np.full(DOF, 0.1)
        tau[rng.randrange(DOF)] = rng.choice([-1.0, 1.0]) * rng.uniform(1.001, 1e6) * TAU_SANITY_NM
        good["tau_Nm"] = tau.tobytes()
    elif kind == "empty_id":
        good["controller_id"] = ""
    elif kind == "negative_seq":
        good["state_seq"] = -rng.randint(1, 10**6)
    else:
        raise ValueError(kind)
    return bytes(msgpack.packb(good))


DECODE_KINDS = (
    "random_bytes",
    "truncated",
    "trailing_bytes",
    "not_a_map",
    "wrong_version",
    "wrong_kind",
    "missing_field",
    "wrong_type",
    "wrong_dof",
    "nan",
    "inf",
    "absurd_torque",
    "empty_id",
    "negative_seq",
)
SEQ_KINDS = ("non_holder", "future_seq", "stale_seq", "duplicate")
CONTROL_KINDS = ("control_garbage", "control_bad_verb", "control_bad_arg", "control_refused")


def _control(rng: random.Random, kind: str) -> bytes:
    if kind == "control_garbage":
        return rng.randbytes(rng.randint(0, 80))
    base = {"v": 1, "kind": "control", "seq": 1, "t_send_ns": 1, "sender_id": "fuzzer"}
    if kind == "control_bad_verb":
        return bytes(msgpack.packb({**base, "verb": rng.choice(["explode", "ESTOP", "", "claim "])}))
    if kind == "control_bad_arg":
        verb, arg = rng.choice([("switch_controller", "lqr"), ("switch_controller", ""), ("estop", "now")])
        return bytes(msgpack.packb({**base, "verb": verb, "arg": arg}))
    verb = rng.choice([VERB_CLAIM, VERB_RELEASE])  # valid, refused: the lease is held by another
    return encode_control(ControlMsg(sender_id="fuzzer", seq=1, t_send_ns=1, verb=verb))


@dataclass
class Fuzzer:
    """Publishes bad messages on the command and control keys and keeps the tally of what
    the robot must count: ``expected`` (reason → count, from the contract's decoders and
    the lease/seq rules), ``stale_min`` (commands that can only be stale)."""

    session: zenoh.Session
    rng: random.Random = field(default_factory=lambda: random.Random(6))
    sent: Counter[str] = field(default_factory=Counter)
    expected: Counter[str] = field(default_factory=Counter)
    stale_min: int = 0
    newest: int = -1
    genuine: list[bytes] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    queries: list[object] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)  # as the robot's last health has it

    def on_state(self, sample: zenoh.Sample) -> None:
        seq = msgpack.unpackb(sample.payload.to_bytes())["seq"]
        with self.lock:
            self.newest = max(self.newest, seq)

    def on_command(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        try:  # the fuzz's own commands come back here too, most of them undecodable
            cmd = decode_command(data, DOF)
        except DecodeError:
            return
        if cmd.controller_id == HOLDER and cmd.seq < FUZZ_SEQ:
            with self.lock:
                self.genuine.append(data)

    def on_health(self, sample: zenoh.Sample) -> None:
        rejected = decode_health(sample.payload.to_bytes()).rejected
        with self.lock:
            self.rejected = {k: v for k, v in rejected.items() if v}

    def taken_in(self) -> bool:
        """Whether the robot's health counts every rejection the decoders predict."""
        with self.lock:
            return self.rejected == {k: v for k, v in self.expected.items() if v}

    def _count_command(self, kind: str, payload: bytes) -> None:
        try:
            cmd = decode_command(payload, DOF)
        except DecodeError as exc:
            self.expected[exc.reason] += 1
            return
        if cmd.controller_id != HOLDER:
            self.expected["lease"] += 1
        elif kind == "future_seq":
            self.expected["future"] += 1
        else:
            assert kind in ("stale_seq", "duplicate"), kind
            self.stale_min += 1

    def run(self, bursts: int, per_burst: int) -> None:
        block = zenoh.CongestionControl.BLOCK  # nothing of the fuzz may get lost on the way
        cmd_pub = self.session.declare_publisher(KEYS.command, congestion_control=block)
        ctl_pub = self.session.declare_publisher(KEYS.control, congestion_control=block)
        kinds = DECODE_KINDS + SEQ_KINDS + CONTROL_KINDS
        try:
            for _ in range(bursts):
                with self.lock:
                    newest, genuine = self.newest, self.genuine[-1] if self.genuine else None
                for _ in range(per_burst):
                    kind = self.rng.choice(kinds)
                    if kind.startswith("control"):
                        payload = _control(self.rng, kind)
                        if self.rng.random() < 0.5:
                            ctl_pub.put(payload)
                        else:  # as a query: the robot and the controller both see it
                            # the reply handler is kept to the end: dropped, it may cancel a
                            # query still on its way (one of ~1 000 went uncounted once)
                            self.queries.append(
                                self.session.get(KEYS.control, payload=payload, target=zenoh.QueryTarget.ALL)
                            )
                        try:
                            decode_control(payload)
                        except DecodeError as exc:
                            self.expected[exc.reason] += 1
                        self.sent[kind] += 1
                        continue
                    if kind == "non_holder":
                        payload = _cmd(newest, cid=self.rng.choice(["intruder", "rabic@fr3 ", "pd@fr3"]))
                    elif kind == "future_seq":
                        payload = _cmd(newest + self.rng.randint(10**6, 10**9))
                    elif kind == "stale_seq":
                        payload = _cmd(newest - self.rng.randint(50, 2000))
                    elif kind == "duplicate":
                        if genuine is None:
                            continue
                        payload = genuine  # the controller's own command, again: stale
                    else:
                        payload = _tampered(self.rng, kind, newest)
                    cmd_pub.put(payload)
                    self._count_command(kind, payload)
                    self.sent[kind] += 1
                time.sleep(0.005)
        finally:
            cmd_pub.undeclare()
            ctl_pub.undeclare()


# ---------------------------------------------------------------- the live test


def _lockstep(spawn: Spawn, tmp: Path, tag: str, fuzz: bool) -> tuple[Fuzzer | None, bool]:
    """One lock-step run of ``STEPS`` (with the fuzzer publishing during it); returns the
    fuzzer and whether the run was deterministic: a robot step that took more than 50 ms
    (the loaded machine) makes the controller restart on it ("stale"), which a lock-step
    run cannot reproduce — such a run is done again."""
    hub = f"tcp/127.0.0.1:{free_port()}"
    emu = spawn(
        f"emulator-{tag}",
        *("emulator", "--model", "fr3", "--lockstep", "--steps", str(STEPS), "--hub", hub),
        *("--log", str(tmp / f"robot-{tag}.npz"), "--stats", str(tmp / f"stats-{tag}.npz")),
    )
    ctl = spawn(
        f"controller-{tag}",
        *("controller", "--robot", "fr3", "--steps", str(STEPS), "--scenario-start", "--hub", hub),
        "--no-rt",  # lock-step, as the lock-step runner starts it: no deadline, normal priority
    )
    fuzzer = None
    if fuzz:
        with open_session(ZenohOptions(hub_endpoint=hub)) as session:
            fuzzer = Fuzzer(session)
            cb = zenoh.handlers.Callback
            subs = [
                session.declare_subscriber(KEYS.state, cb(fuzzer.on_state, indirect=False)),
                session.declare_subscriber(KEYS.command, cb(fuzzer.on_command, indirect=False)),
                session.declare_subscriber(KEYS.health, cb(fuzzer.on_health, indirect=False)),
            ]
            f = fuzzer
            wait_for(lambda: f.newest >= 200 and f.genuine, 60.0, "the lock-step exchange under way")
            fuzzer.run(bursts=200, per_burst=20)
            end_of_fuzz = fuzzer.newest
            # the robot still runs and takes in the whole fuzz: its control messages wait
            # their turn for a Python thread of the robot's, so this session stays until
            # the robot's health (10 Hz) counts every rejection predicted, or the robot ends
            wait_for(lambda: f.newest >= end_of_fuzz + 300, 30.0, "300 more steps after the fuzz")
            deadline = time.monotonic() + 30.0
            while not f.taken_in() and f.newest < STEPS - 100 and time.monotonic() < deadline:
                time.sleep(0.01)
            print(f"fuzz: ended at step {end_of_fuzz}, all counted {f.taken_in()} at step {f.newest}")
            for sub in subs:
                sub.undeclare()
        assert fuzzer.newest < STEPS, "the fuzz ran while the robot ran"
    assert ctl.popen.wait(timeout=120) == 0, ctl.output()[-2000:]
    assert emu.popen.wait(timeout=60) == 0, emu.output()[-2000:]
    stale = re.search(r"(\d+) stale events", ctl.output())
    assert stale, ctl.output()[-2000:]
    return fuzzer, stale.group(1) == "0"


def test_fuzzing_the_live_keys_changes_nothing(spawn: Spawn, tmp_path: Path) -> None:
    for _ in range(3):
        if _lockstep(spawn, tmp_path, "clean", fuzz=False)[1]:
            break
    else:
        pytest.fail("three lock-step runs with stale restarts: the machine is overloaded")
    for _ in range(3):
        fuzz, deterministic = _lockstep(spawn, tmp_path, "fuzz", fuzz=True)
        if deterministic:
            break
    else:
        pytest.fail("three fuzzed lock-step runs with stale restarts: the machine is overloaded")
    assert fuzz is not None

    with np.load(tmp_path / "robot-clean.npz") as a, np.load(tmp_path / "robot-fuzz.npz") as b:
        for name in ("q", "dq", "tau_applied", "tau_measured", "tau_ext", "t_s"):
            assert np.array_equal(a[name], b[name]), f"{name} differs: bad input reached the robot"
    with np.load(tmp_path / "stats-fuzz.npz") as s:
        counters = json.loads(str(s["counters"]))
    total = sum(fuzz.sent.values())
    assert counters["rejected"] == dict(fuzz.expected), (counters["rejected"], dict(fuzz.expected))
    assert counters["stale"] >= fuzz.stale_min
    out = max(tmp_path.glob("emulator-fuzz-*.log"), key=lambda p: p.stat().st_mtime).read_text()
    warnings = out.count("rejected command") + out.count("rejected control")
    assert warnings < 100 < total / 10, f"{warnings} log lines for {total} bad messages: not rate-limited"
    print(
        f"\nfuzz: {total} bad messages of {len(fuzz.sent)} kinds {dict(sorted(fuzz.sent.items()))}; "
        f"robot rejected {dict(sorted(counters['rejected'].items()))} (= the decoders' verdicts), "
        f"stale {counters['stale']} (>= {fuzz.stale_min}); {warnings} log lines; trajectory bit-identical"
    )


# ---------------------------------------------------------------- the single-writer lease


def _verb(verb: str, sender: str = "test-operator") -> ControlMsg:
    return ControlMsg(sender_id=sender, seq=3, t_send_ns=time.monotonic_ns(), verb=verb)


def _claim(session: zenoh.Session, sender: str, verb: str = VERB_CLAIM) -> tuple[bool, str]:
    msg = _verb(verb, sender)
    for r in session.get(
        KEYS.control,
        payload=encode_control(msg),
        timeout=2.0,
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE,
    ):
        if r.ok is not None:
            rep = decode_control_reply(r.ok.payload.to_bytes())
            if rep.responder_id == "fr3":
                return rep.ok, rep.lease_holder
    raise AssertionError(f"no reply from the robot to {verb}")


def test_second_controller_is_refused_and_the_lease_follows_its_holder(
    spawn: Spawn, hub: str, zsession: zenoh.Session
) -> None:
    health = Collector(decode_health)
    sub = zsession.declare_subscriber(KEYS.health, health)
    spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, "--rt")
    first = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, "--rt")
    wait_for(lambda: health.last() is not None and health.last().lease_holder == HOLDER, 60.0, "the lease")

    # an undecodable control query gets exactly one error reply, from the robot (zenoh adds
    # a local "Timeout" for the controller's queryable, which answers only its own verbs)
    n_bad = health.last().rejected.get("malformed", 0)
    replies = list(
        zsession.get(KEYS.control, payload=b"\x93not-a-control", target=zenoh.QueryTarget.ALL, timeout=2.0)
    )
    answers = [r for r in replies if r.ok is not None or r.err.payload.to_bytes() != b"Timeout"]
    assert len(answers) == 1
    assert answers[0].ok is None
    assert answers[0].err.payload.to_bytes().decode().startswith("rejected control message: malformed")
    wait_for(lambda: health.last().rejected.get("malformed", 0) > n_bad, 5.0, "the rejection counted")

    other = spawn("controller-other", "controller", "--robot", "fr3", "--id", "other", "--hub", hub)
    assert other.popen.wait(timeout=60) == 2
    assert (
        "rabic: error: robot 'fr3' refused the command lease: it is held by controller 'rabic@fr3'; "
        "stop that controller first"
    ) in other.output()

    # commands from a non-holder are rejected and counted
    pub = zsession.declare_publisher(KEYS.command)
    n0 = health.last().rejected.get("lease", 0)
    for i in range(200):
        pub.put(_cmd(0, cid="other", seq=i))
    wait_for(lambda: health.last().rejected.get("lease", 0) >= n0 + 200, 5.0, "200 lease rejections")
    pub.undeclare()
    assert health.last().lease_holder == HOLDER

    # released on exit: the other controller takes over
    assert first.stop() == 0
    other = spawn("controller-other", "controller", "--robot", "fr3", "--id", "other", "--hub", hub, "--rt")

    def other_drives() -> bool:
        h = health.last()
        if h.reflex:  # tripped by the loaded machine at some point: the reflex holds until recover
            zsession.get(KEYS.control, payload=encode_control(_verb("recover")), target=zenoh.QueryTarget.ALL)
            time.sleep(0.5)
        return bool(h.lease_holder == "other" and h.mode == "move")

    wait_for(other_drives, 30.0, "the other controller driving")

    # on a kill the lease lapses after 1 s of silence, not before
    t_kill = time.monotonic()
    other.signal(signal.SIGKILL)
    other.popen.wait(timeout=10)
    assert _claim(zsession, "probe") == (False, "other")
    wait_for(lambda: time.monotonic() - t_kill > 1.2, 2.0, "the lease timeout")
    assert _claim(zsession, "probe") == (True, "probe")
    assert _claim(zsession, "probe", VERB_RELEASE) == (True, "")
    sub.undeclare()
