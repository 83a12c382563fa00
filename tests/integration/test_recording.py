# mypy: disallow-untyped-calls=False
"""`rabic record` and `rabic replay` with real processes: a recording that loses nothing.

"Nothing lost" is checked against the senders' own counts: per sender and key the
recorded ``seq`` run has no gap, ends at the sender's last message (the emulator logs its
last state seq, the controller the number of commands it sent) and the raw and JSON
channels agree. A recorder cannot hear what was published before its link to the sender
was up (a few ms to ~0.3 s after a process starts); from its first message on nothing may
be missing. The ~10 s run is in CI; the 60 s run is ``slow``.

The emulator and the controller run with ``--rt`` (SCHED_FIFO for all their threads, as
``rabic up --rt`` and a deployed robot do). Without it, on a machine loaded to several
times its cores (other tests), a sender's Zenoh transmit thread can wait more than the
16 ms its real-time queue covers (``REAL_TIME_QUEUE_BATCHES``) and Zenoh drops samples
for every subscriber at once, the controller included: a loss at the sender that no
recorder can undo. The recorder itself needs no real-time priority.
"""

from __future__ import annotations

import itertools
import json
import re
import signal
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader

from rabic_contract.codec import decode_command, decode_health, decode_meta, decode_state, decode_telemetry
from rabic_contract.keys import RobotKeys
from rabic_recorder import timeline
from rabic_recorder.recorder import KINDS, ReadResult, read_recording
from tests.integration.conftest import Collector, Proc, wait_for

pytestmark = pytest.mark.integration

KEYS = RobotKeys.for_robot("fr3")
Spawn = Callable[..., Proc]
EMU_RT = ("--rt", "--cpus", "1")
CTL_RT = ("--rt", "--cpus", "0")
DECODE: dict[str, Callable[[bytes], Any]] = {
    "state": lambda b: decode_state(b, 7),
    "command": lambda b: decode_command(b, 7),
    "telemetry": lambda b: decode_telemetry(b, 7),
    "health": decode_health,
    "meta": decode_meta,
}


def _sender(kind: str, msg: Any) -> str:
    if kind in ("command", "telemetry"):
        return str(msg.controller_id)
    return str(msg.meta.robot_id if kind == "meta" else msg.robot_id)


def _number(proc: Proc, pattern: str) -> int:
    m = re.search(pattern, proc.output())
    assert m, f"{proc.name}: no {pattern!r} in its output:\n{proc.output()[-2000:]}"
    return int(m.group(1))


def _start_recorder(spawn: Spawn, hub: str, out: Path, *extra: str) -> Proc:
    rec = spawn("recorder", "record", "--robot", "fr3", "--out", str(out), "--hub", hub, *extra)
    rec.wait_output("recording robot 'fr3'", 20.0)
    return rec


@dataclass
class Pair:
    """A running emulator and controller, and the robot's health as seen by the test."""

    emu: Proc
    ctl: Proc
    health: Collector
    sub: zenoh.Subscriber[None]


def _run_pair(spawn: Spawn, hub: str, zsession: zenoh.Session, seconds: float) -> Pair:
    """Emulator and controller at 1 kHz until the robot has ticked ``seconds`` since the
    controller took the lease."""
    health = Collector(decode_health)
    sub = zsession.declare_subscriber(KEYS.health, health)
    emu = spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, *EMU_RT)
    ctl = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, *CTL_RT)
    h0 = wait_for(
        lambda: next((h for h in health.snapshot() if h.lease_holder), None), 40.0, "the controller's lease"
    )
    until = h0.tick + int(seconds * 1000)
    wait_for(lambda: health.last().tick >= until, seconds * 3 + 20.0, f"{seconds} s of ticks", poll_s=0.1)
    return Pair(emu, ctl, health, sub)


def _stop_pair(pair: Pair) -> tuple[int, int]:
    """Stop both; returns (commands sent, last state seq) from their logs."""
    assert pair.ctl.stop() == 0
    t_stop = time.monotonic_ns()
    assert pair.emu.stop() == 0
    # the emulator's final health went out just before it exited; let it reach the recorder
    wait_for(lambda: any(h.t_send_ns > t_stop for h in pair.health.snapshot()), 5.0, "the final health")
    time.sleep(0.3)
    pair.sub.undeclare()
    sent = _number(pair.ctl, r"controller stopped: (\d+) states served")
    last_state = _number(pair.emu, r"last state seq (\d+)")
    return sent, last_state


def _check_recording(path: Path) -> dict[str, dict[str, list[int]]]:
    """Every raw payload decodes, JSON matches raw; returns seqs per kind and sender."""
    res = ReadResult()
    raw: dict[str, list[Any]] = defaultdict(list)
    jsons: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for m in read_recording(path, res):
        if m.raw:
            msg = DECODE[m.kind](m.data)  # raises if the recorder kept a bad payload
            raw[m.kind].append((msg, m))
        else:
            jsons[m.kind].append(json.loads(m.data))
    assert res.complete, res.error
    seqs: dict[str, dict[str, list[int]]] = defaultdict(lambda: defaultdict(list))
    for kind, items in raw.items():
        assert [j["seq"] for j in jsons[kind]] == [msg.seq for msg, _ in items], kind
        for (msg, rec), js in zip(items, jsons[kind], strict=True):
            assert rec.publish_time_ns == msg.t_send_ns and rec.sequence == msg.seq & 0xFFFFFFFF
            if kind != "meta":
                seqs[kind][_sender(kind, msg)].append(msg.seq)
            assert js["kind"] == kind
    states = raw["state"]
    # publish and log times: on one machine the recorder receives after the robot sends
    # (a loaded machine may keep the recorder waiting for a CPU: a loose upper bound)
    lat_ms = np.array([(r.log_time_ns - r.publish_time_ns) * 1e-6 for _, r in states])
    assert lat_ms.min() >= 0.0 and np.median(lat_ms) < 2000.0, (lat_ms.min(), np.median(lat_ms))
    first = jsons["state"][0]
    assert len(first["q_rad"]) == 7 and len(first["pose_ee"]) == 16 and first["robot_id"] == "fr3"
    assert all(isinstance(x, float) for x in first["tau_cmd_Nm"])
    assert set(jsons["health"][0]["rtt_us"]) == {"count", "p50", "p90", "p99", "p999", "max"}
    assert raw["meta"], "the robot's meta is recorded"
    return seqs


def _assert_contiguous(seqs: list[int], what: str) -> None:
    gaps = [(a, b) for a, b in itertools.pairwise(seqs) if b != a + 1]
    assert not gaps, f"{what}: {sum(b - a - 1 for a, b in gaps)} missing around {gaps[:5]}"


def _foxglove_view(path: Path) -> dict[str, tuple[str, str]]:
    """What a Foxglove-like reader sees through the summary: topic -> (encoding, schema)."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    out = {}
    for ch in summary.channels.values():
        schema = summary.schemas.get(ch.schema_id)
        out[ch.topic] = (ch.message_encoding, schema.encoding if schema else "")
        if schema is not None and schema.encoding == "jsonschema":
            assert json.loads(schema.data)["properties"], ch.topic
    return out


def _check_inspect(path: Path, states: int, commands: int) -> None:
    """`rabic inspect` (its own process, as a user runs it) on a real run: every state and
    command paired, the robot's own count read, most states answered in time (generous: a
    loaded CI machine misses some)."""
    summary = path.with_suffix(".inspect.json")
    proc = subprocess.run(
        [sys.executable, "-m", "rabic_cli.main", "inspect", str(path), "--json", str(summary)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "reflex trips: 0" in proc.stdout, proc.stdout
    s = json.loads(summary.read_text())["summary"]
    n_awaited = s["in_time"] + s["late"] + s["unanswered"]
    assert s["states"] == states and s["commands"] == commands and s["answered_more_than_once"] == 0
    # every command answered a recorded state (the recorder was up before the controller)
    assert s["answered"] == commands, s
    # answered states the robot did not await are the run's edges only: those it sent idle
    # before the controller's first command reached it, and those after it released the lease
    tl = timeline.load(path)
    awaited = np.flatnonzero(tl.status != 3)
    edges = np.flatnonzero(tl.answered & (tl.status == 3))
    assert ((edges < awaited[0]) | (edges > awaited[-1])).all(), (edges, awaited[[0, -1]])
    assert n_awaited >= 0.9 * states and s["in_time"] >= 0.9 * n_awaited, s
    assert s["robot_reported"]["reported"] and s["robot_reported"]["cycles"] > 0
    assert 0.0 < s["answer_us"]["p50"] < s["deadline_us"] and s["clock_warning"] == ""


@pytest.mark.parametrize(
    "seconds", [pytest.param(10.0, id="10s"), pytest.param(60.0, id="60s", marks=pytest.mark.slow)]
)
def test_recording_at_1khz_loses_nothing(
    spawn: Spawn, hub: str, zsession: zenoh.Session, tmp_path: Path, seconds: float
) -> None:
    out = tmp_path / "run.mcap"
    rec = _start_recorder(spawn, hub, out)
    sent, last_state = _stop_pair(_run_pair(spawn, hub, zsession, seconds))
    rec.signal(signal.SIGINT)
    assert rec.popen.wait(timeout=60) == 0, rec.output()[-2000:]
    assert "seq gaps 0" in rec.output()

    seqs = _check_recording(out)
    (state_seqs,) = seqs["state"].values()
    (cmd_seqs,) = seqs["command"].values()
    _assert_contiguous(state_seqs, "state")
    _assert_contiguous(cmd_seqs, "command")
    for kind in ("telemetry", "health"):
        for sender, s in seqs[kind].items():
            _assert_contiguous(s, f"{kind} from {sender}")
    assert state_seqs[-1] == last_state, "the recording ends with the robot's last state"
    assert cmd_seqs[-1] == sent - 1, "... and with the controller's last command"
    lost = (last_state - state_seqs[0] + 1 - len(state_seqs)) + (sent - cmd_seqs[0] - len(cmd_seqs))
    assert lost == 0
    assert len(state_seqs) >= seconds * 900 and len(cmd_seqs) >= seconds * 800
    view = _foxglove_view(out)
    for kind in KINDS:
        assert view[f"/rabic/fr3/{kind}"] == ("json", "jsonschema")
        assert view[f"/raw/rabic/fr3/{kind}"] == ("msgpack", "")
    _check_inspect(out, len(state_seqs), len(cmd_seqs))
    print(
        f"\nrecorded {seconds:.0f} s: states {len(state_seqs)} (seq {state_seqs[0]}..{last_state}), "
        f"commands {len(cmd_seqs)} of {sent} sent (seq {cmd_seqs[0]}..), "
        f"telemetry {sum(map(len, seqs['telemetry'].values()))}, "
        f"health {sum(map(len, seqs['health'].values()))}; lost {lost}; {out.stat().st_size >> 10} KiB"
    )


def test_recording_survives_sigkill_up_to_the_last_chunk(
    spawn: Spawn, hub: str, zsession: zenoh.Session, tmp_path: Path
) -> None:
    out = tmp_path / "killed.mcap"
    rec = _start_recorder(spawn, hub, out, "--chunk-seconds", "0.5")
    states = Collector(lambda b: decode_state(b, 7))
    sub = zsession.declare_subscriber(KEYS.state, states)
    spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, *EMU_RT)
    wait_for(lambda: len(states.snapshot()) > 4000, 40.0, "4 s of states")
    t_kill = time.monotonic_ns()
    rec.signal(signal.SIGKILL)
    rec.popen.wait(timeout=10)
    sub.undeclare()
    res = ReadResult()
    got = [m for m in read_recording(out, res, raw=True) if m.kind == "state"]
    assert not res.complete and res.error, "a killed recorder leaves no footer"
    seqs = [decode_state(m.data, 7).seq for m in got]
    _assert_contiguous(seqs, "state (completed chunks)")
    tail_s = (t_kill - got[-1].log_time_ns) * 1e-9
    # at most one chunk (0.5 s) plus the time for the next message to close it is lost
    assert tail_s < 1.5, f"the readable part ends {tail_s:.2f} s before the kill"
    assert len(seqs) > 2500
    print(f"\nSIGKILL: {len(seqs)} states readable, the last {tail_s * 1e3:.0f} ms before the kill lost")
    # replaying it (a truncated file) onto the keys of the robot that runs is refused
    player = spawn("replay", "replay", str(out), "--hub", hub)
    assert player.popen.wait(timeout=60) == 2, player.output()
    assert "robot 'fr3' is alive" in player.output() and "--robot NEWID" in player.output()


def test_up_with_record_records_the_whole_run(
    spawn: Spawn, hub: str, zsession: zenoh.Session, tmp_path: Path
) -> None:
    out = tmp_path / "up.mcap"
    health = Collector(decode_health)
    sub = zsession.declare_subscriber(KEYS.health, health)
    up = spawn("up", "up", "--no-dashboard", "--rt", "--record", str(out), "--hub", hub)
    h0 = wait_for(
        lambda: next((h for h in health.snapshot() if h.lease_holder), None), 60.0, "the controller's lease"
    )
    wait_for(lambda: health.last().tick > h0.tick + 3000, 30.0, "3 s of control", poll_s=0.1)
    sub.undeclare()
    up.signal(signal.SIGINT)
    assert up.popen.wait(timeout=60) == 0, up.output()[-3000:]
    assert "recorder   pid" in up.output() and "recorder 0" in up.output()
    seqs = _check_recording(out)
    for kind in ("state", "command", "telemetry", "health"):
        assert seqs[kind], f"no {kind} recorded"
        for sender, s in seqs[kind].items():
            _assert_contiguous(s, f"{kind} from {sender}")
    (states,) = seqs["state"].values()
    (commands,) = seqs["command"].values()
    # the controller starts once the recorder has subscribed: its whole run is in the file
    assert commands[0] == 0, f"the recording starts at the controller's command {commands[0]}"
    assert states[0] < h0.tick and len(states) > 3000, (states[0], h0.tick, len(states))


def _record_short_run(spawn: Spawn, hub: str, zsession: zenoh.Session, out: Path) -> None:
    rec = _start_recorder(spawn, hub, out)
    _stop_pair(_run_pair(spawn, hub, zsession, 2.0))
    rec.signal(signal.SIGINT)
    assert rec.popen.wait(timeout=30) == 0


def test_replay_republishes_at_pace_under_another_id(
    spawn: Spawn, hub: str, zsession: zenoh.Session, tmp_path: Path
) -> None:
    out = tmp_path / "short.mcap"
    _record_short_run(spawn, hub, zsession, out)
    recorded: dict[str, list[Any]] = defaultdict(list)
    for m in read_recording(out, raw=True):
        recorded[m.kind].append(m)
    span_s = (recorded["state"][-1].log_time_ns - recorded["state"][0].log_time_ns) * 1e-9

    got: dict[str, list[bytes]] = defaultdict(list)

    def collect(kind: str) -> Callable[[zenoh.Sample], None]:
        return lambda s: got[kind].append(s.payload.to_bytes())

    keys = RobotKeys.for_robot("fr3-replay")
    subs = [
        zsession.declare_subscriber(getattr(keys, k), collect(k))
        for k in ("state", "command", "telemetry", "health")
    ]
    speed = 4.0
    t0 = time.monotonic()
    player = spawn("replay", "replay", str(out), "--robot", "fr3-replay", "--speed", str(speed), "--hub", hub)
    wait_for(lambda: len(got["state"]) > 100, 30.0, "replayed states")
    metas = [r.ok for r in zsession.get(keys.meta, timeout=2.0) if r.ok is not None]
    assert [decode_meta(m.payload.to_bytes()).meta.robot_id for m in metas] == ["fr3-replay"]
    assert player.popen.wait(timeout=60) == 0, player.output()
    wall = time.monotonic() - t0
    wait_for(
        lambda: len(got["state"]) >= len(recorded["state"]),
        5.0,
        f"every replayed state (recorded {len(recorded['state'])})",
    )
    for sub in subs:
        sub.undeclare()
    for kind in ("state", "command", "telemetry", "health"):  # none dropped, even on a loaded machine
        assert len(got[kind]) == len(recorded[kind]), (kind, len(got[kind]), len(recorded[kind]))
    # command and telemetry do not name the robot: the exact bytes; state/health re-encoded
    assert got["command"] == [m.data for m in recorded["command"]]
    assert got["telemetry"] == [m.data for m in recorded["telemetry"]]
    for new, old in zip(got["state"], recorded["state"], strict=True):
        a, b = decode_state(new, 7), decode_state(old.data, 7)
        assert a.robot_id == "fr3-replay" and (a.seq, a.t_send_ns) == (b.seq, b.t_send_ns)
        assert np.array_equal(a.state.q_rad, b.state.q_rad) and a.state.mode == b.state.mode
    assert [decode_health(h).robot_id for h in got["health"]] == ["fr3-replay"] * len(got["health"])
    # the pace: span / speed, plus process start-up (generous: a loaded machine)
    assert span_s / speed * 0.8 < wall < span_s / speed + 15.0, (span_s, wall)
    assert "replayed" in player.output()
