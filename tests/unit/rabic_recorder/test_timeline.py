"""`rabic inspect`'s reading of a recording: states paired with the commands that answered
them, whatever order the recorder wrote them in.

The recording is written with the recorder's own writer from a script of what the robot
and the controller did (below), so every expectation is known exactly.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rabic_cli.main import main
from rabic_contract import codec
from rabic_contract.clock import LatencySummary
from rabic_contract.errors import ParameterError
from rabic_contract.messages import CONSECUTIVE_MISS_LIMIT, CommandMsg, HealthMsg, MetaMsg, StateMsg
from rabic_recorder import timeline
from rabic_recorder.recorder import RecordingError, RecordingWriter, _Decoded
from robot_runtime.deadline import DeadlineMonitor
from tests.unit.rabic_contract.contract_samples import sample_meta, sample_state

MS = 1_000_000
T0 = 5_000 * MS  # the robot's first state [ns, CLOCK_MONOTONIC]
RESTART = T0 + 100 * MS  # the restarted robot's first state
REASON = "communication_constraints_violation"

# what the robot and the controller did (epoch 0: seq 0-39; after a restart, seq 0-9)
IDLE = range(0, 5)  # nobody holds the lease: no answer awaited
LATE_US = {10: 1500, 13: 2500}  # answered after the 900 µs deadline
NEVER = {11, 12, *range(30, 36)}  # not answered
TWICE = 20  # answered by two commands
LAGGED = range(15, 20)  # the recorder wrote the state 3 ms late, after its command
REFLEX = range(36, 40)  # the robot in its reflex after the run 30-35
ARRIVED_LATE = 25  # answered at 300 µs, but the robot counted it missed
ROBOT_MISSED = {*LATE_US, *NEVER, ARRIVED_LATE}  # each state's success rate says so


def _state(seq: int, t_ns: int, mode: str, reflex: bool = False, success_rate: float = 1.0) -> StateMsg:
    st = dataclasses.replace(
        sample_state(), tick=seq, time_s=seq * 1e-3, mode=mode, reflex=reflex, success_rate=success_rate
    )
    return StateMsg(robot_id="fr3", seq=seq, t_send_ns=t_ns, state=st)


def _health(seq: int, t_ns: int, misses: int, reflex: bool) -> HealthMsg:
    lat = LatencySummary(count=1, p50_us=300.0, p90_us=300.0, p99_us=300.0, p999_us=300.0, max_us=300.0)
    return HealthMsg(
        robot_id="fr3",
        seq=seq,
        t_send_ns=t_ns,
        tick=seq,
        cycles=seq,
        misses=misses,
        stale=0,
        rejected={},
        consecutive_misses=6 if reflex else 0,
        consecutive_misses_max=6 if reflex else 2,
        success_rate=0.9,
        success_rate_min=0.9,
        rtt_us=lat,
        jitter_us=lat,
        reflex=reflex,
        reflex_reason=REASON if reflex else "",
        mode="reflex" if reflex else "move",
        lease_holder="ctl",
        success_rate_min_recent=0.9,
        consecutive_misses_max_recent=6 if reflex else 4,
    )


def _write(path: Path, *, finish: bool = True) -> None:
    """The script above as a recording (``finish=False``: as a SIGKILL leaves it)."""
    fh = open(path, "wb")  # noqa: SIM115 (left open on purpose when not finished)
    w = RecordingWriter(fh, "fr3", chunk_s=1.0, chunk_size=4096)
    msgs: list[tuple[str, bytes, int, int, int]] = []  # kind, payload, log time, seq, t_send

    def put(kind: str, payload: bytes, log_ns: int, seq: int, t_ns: int) -> None:
        msgs.append((kind, payload, log_ns, seq, t_ns))

    meta = MetaMsg(seq=0, t_send_ns=T0 - MS, meta=sample_meta())
    put("meta", codec.encode_meta(meta), T0 - MS, 0, T0 - MS)
    cmd_seq = 0

    def answer(state_seq: int, t_ns: int) -> None:
        nonlocal cmd_seq
        c = CommandMsg(
            controller_id="ctl", seq=cmd_seq, t_send_ns=t_ns, state_seq=state_seq, tau_Nm=np.zeros(7)
        )
        put("command", codec.encode_command(c), t_ns + 50_000, cmd_seq, t_ns)
        cmd_seq += 1

    mon = DeadlineMonitor()  # labels each state with the robot's success rate
    for seq in range(40):
        t = T0 + seq * MS
        mode = "idle" if seq in IDLE else "reflex" if seq in REFLEX else "move"
        lag = 3 * MS if seq in LAGGED else 40_000
        st = _state(seq, t, mode, seq in REFLEX, mon.success_rate)
        put("state", codec.encode_state(st), t + lag, seq, t)
        if mode == "move":
            if seq in ROBOT_MISSED:
                mon.miss(seq)
            else:
                mon.hit(300_000)
        if mode == "move" and seq not in NEVER:
            answer(seq, t + LATE_US.get(seq, 300) * 1000)
            if seq == TWICE:
                answer(seq, t + 400_000)
    for seq, misses, reflex in ((0, 0, False), (20, 4, False), (37, 10, True)):
        put("health", codec.encode_health(_health(seq, T0 + seq * MS + 100_000, misses, reflex)), 0, seq, 0)
    for seq in range(10):  # the robot again, restarted: its counters from 0
        t = RESTART + seq * MS
        put("state", codec.encode_state(_state(seq, t, "move")), t + 40_000, seq, t)
        answer(seq, t + 300_000)
    put("health", codec.encode_health(_health(5, RESTART + 5 * MS, 0, False)), 0, 5, 0)
    put("command", b"\x81\xa1v\x07", RESTART + 20 * MS, 0, 0)  # not a command: rejected
    for kind, payload, log_ns, seq, t_ns in msgs:
        if kind == "health":
            log_ns = t_ns = codec.decode_health(payload).t_send_ns
        header = None if payload.startswith(b"\x81") else _Decoded(seq, t_ns, "x")
        w.write(kind, payload, log_ns, header)
    if finish:
        w.finish({"states": "50"})
        fh.close()
    else:
        w.maybe_flush(2**62)  # the chunks reach the file; no summary, no footer
        fh.flush()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("timeline") / "run.mcap"
    _write(path)
    return path


def _status_of(tl: timeline.Timeline, epoch: int, seq: int) -> int:
    (i,) = np.flatnonzero((tl.state_epoch == epoch) & (tl.state_seq == seq))
    return int(tl.status[i])


def _expected_status(seq: int) -> int:
    if seq in IDLE or seq in REFLEX:
        return 3
    if seq in NEVER:
        return 2
    return 1 if seq in LATE_US else 0


def test_every_state_is_paired_with_its_first_answer_whatever_the_file_order(recording: Path) -> None:
    tl = timeline.load(recording)
    assert tl.complete and tl.n_states == 50 and tl.robot_id == "fr3" and tl.dof == 7
    assert tl.deadline_ns == 900_000  # the paced robot's: a 1 ms period less its 100 µs margin
    assert tl.controllers == ["ctl"] and tl.rejected == {"command": 1}
    assert [_status_of(tl, 0, s) for s in range(40)] == [_expected_status(s) for s in range(40)]
    assert [_status_of(tl, 1, s) for s in range(10)] == [0] * 10
    # the answer times, and the first of two answers
    i = {int(s): k for k, s in enumerate(tl.state_seq[:40])}
    assert tl.answer_ns[i[13]] == 2_500_000 and tl.answer_ns[i[16]] == 300_000
    assert tl.answers[i[TWICE]] == 2 and tl.answer_ns[i[TWICE]] == 300_000
    # the restarted robot's states pair with its own commands, not with epoch 0's
    assert (tl.answers[40:] == 1).all() and (tl.answer_ns[40:] == 300_000).all()
    assert tl.clock_warning == ""
    # times from the recording's first arrival (the meta, 1 ms before the first state)
    assert tl.t_s[0] == pytest.approx(1e-3)


def test_runs_trips_and_the_summary(recording: Path) -> None:
    tl = timeline.load(recording)
    runs = timeline.miss_runs(tl)
    assert [(r.tick, r.length, r.late, r.unanswered) for r in runs] == [(10, 4, 2, 2), (30, 6, 0, 6)]
    assert runs[0].worst_answer_us == pytest.approx(2500.0)
    (trip,) = timeline.trips(tl)
    assert trip.tick == 36 and trip.reason == REASON
    # the robot trips after 20 misses in a row: its last 20 awaited states, 16-35, were
    # answered in time (16-29, as far as the controller knows) or never (30-35)
    assert (trip.late, trip.unanswered, trip.in_time) == (0, 6, 14)
    assert trip.worst_answer_us == pytest.approx(300.0)
    s = timeline.summarise(tl, bucket_s=0.05)
    assert (s["in_time"], s["late"], s["unanswered"], s["not_awaited"]) == (31, 2, 8, 9)
    assert s["answered_more_than_once"] == 1 and s["robot_restarts"] == 1
    assert s["answered"] == 23 + 10  # epoch 0: 5-35 less the 8 never; epoch 1: all
    # the robot's own count: its counter's growth (0 → 4 → 10), then a restart from 0
    assert s["robot_reported"]["misses"] == 10 and s["robot_reported"]["longest_run"] == 6
    assert s["missed_by_the_controller_in_the_reported_span"] == 10  # all of them, here
    assert [b["states"] for b in s["buckets"]] == [40, 10]
    assert s["trips"][0]["before"]["unanswered"] == 6
    assert s["max_state_gap_us"] == pytest.approx(1000.0)  # the restart's gap is not a gap


def test_a_window_lists_states_and_health_around_a_time(recording: Path) -> None:
    tl = timeline.load(recording)
    (trip,) = timeline.trips(tl)
    rows = timeline.window(tl, trip.t_s, before_ms=7.5, after_ms=1.5)
    states = [r for r in rows if r["kind"] == "state"]
    assert [r["tick"] for r in states] == list(range(29, 38))
    assert [r["status"] for r in states][:8] == ["in time"] + ["unanswered"] * 6 + ["not awaited"]
    (health,) = [r for r in rows if r["kind"] == "health"]
    assert health["reflex"] and health["reflex_reason"] == REASON and health["misses"] == 10
    assert states[0]["gap_us"] == pytest.approx(1000.0) and states[0]["answer_us"] == pytest.approx(300.0)
    with pytest.raises(ParameterError):
        timeline.window(tl, trip.t_s, before_ms=-1.0, after_ms=0.0)


def test_a_span_read_through_the_index_pairs_like_the_whole_file(recording: Path) -> None:
    whole = timeline.load(recording)
    part = timeline.load(recording, span_s=(0.014, 0.032))
    # widened by the pairing margin, the span holds every state; each paired the same way
    assert part.n_states == whole.n_states
    assert (part.status == whole.status).all() and (part.answer_ns == whole.answer_ns).all()


def test_a_truncated_recording_is_read_to_its_last_chunk(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    _write(path, finish=False)
    tl = timeline.load(path)
    assert not tl.complete and tl.error
    assert tl.n_states == 50 and timeline.summarise(tl)["late"] == 2


def test_a_recording_without_states_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "empty.mcap"
    with open(path, "wb") as fh:  # a recorder that heard only the robot's meta
        w = RecordingWriter(fh, "fr3", chunk_s=1.0, chunk_size=4096)
        meta = MetaMsg(seq=0, t_send_ns=T0, meta=sample_meta())
        w.write("meta", codec.encode_meta(meta), T0, _Decoded(0, T0, "fr3"))
        w.finish({})
    s = timeline.summarise(timeline.load(path))
    assert (s["states"], s["commands"], s["trips"], s["buckets"]) == (0, 0, [], [])
    assert main(["inspect", str(path)]) == 0 and "0 states" in capsys.readouterr().out
    assert main(["inspect", str(path), "--at", "1"]) == 0
    assert "nothing recorded in that window" in capsys.readouterr().out


def test_bad_requests_are_refused(recording: Path, tmp_path: Path) -> None:
    with pytest.raises(ParameterError):
        timeline.load(recording, span_s=(2.0, 1.0))
    with pytest.raises(ParameterError):
        timeline.load(recording, deadline_us=0.0)
    with pytest.raises(ParameterError):
        timeline.summarise(timeline.load(recording), bucket_s=0.0)
    other = tmp_path / "not.mcap"
    other.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError):
        timeline.load(other)
    with pytest.raises(RecordingError):
        timeline.load(tmp_path / "missing.mcap")


def test_a_deadline_given_moves_the_late_line(recording: Path) -> None:
    s = timeline.summarise(timeline.load(recording, deadline_us=2000.0))
    assert (s["late"], s["deadline_us"]) == (1, 2000.0)


def test_rabic_inspect_prints_and_writes_what_it_found(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "summary.json"
    assert main(["inspect", str(recording), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "reflex trips: 1" in text and REASON in text and "0 late, 6 never and 14 in time" in text
    assert json.loads(out.read_text())["summary"]["unanswered"] == 8
    assert "it missed 11, answered late 2, never 8, in time 1" in text
    assert main(["inspect", str(recording), "--trips", "--before-ms", "2.5", "--after-ms", "0.5"]) == 0
    text = capsys.readouterr().out
    assert "reflex at" in text and text.count("unanswered") == 2
    at = tmp_path / "at.json"
    assert (
        main(
            [
                "inspect",
                str(recording),
                "--at",
                "0.012",
                "--before-ms",
                "1.5",
                "--after-ms",
                "1.5",
                "--json",
                str(at),
            ]
        )
        == 0
    )
    rows = json.loads(at.read_text())["rows"]
    assert [r["status"] for r in rows if r["kind"] == "state"] == ["late", "unanswered", "unanswered"]
    assert [r["robot"] for r in rows if r["kind"] == "state"] == ["missed"] * 3
    # both modes at once: refused, nothing written
    refused = tmp_path / "refused.json"
    assert main(["inspect", str(recording), "--at", "1", "--trips", "--json", str(refused)]) == 2
    assert not refused.exists() and "--at/--trips" in capsys.readouterr().err
    # a JSON file nowhere to be written: refused before the recording is read
    assert main(["inspect", str(recording), "--json", str(tmp_path / "no" / "such.json")]) == 2
    assert "--json" in capsys.readouterr().err


def _robot_run(rng: np.random.Generator, n: int, *, reset_at: int, seq0: int = 0) -> dict[str, list[Any]]:
    """States as the robot's own deadline monitor labels them (the rate taken before each
    state's cycle, a cycle closed only in ``move``): idle first, random misses with bursts,
    a run of 20 into the reflex, its recovery, and a counter reset while moving."""
    mon = DeadlineMonitor()
    out: dict[str, list[Any]] = {"sr": [], "seq": [], "awaited": [], "truth": []}
    idle_until, reflex_left = 30, 0
    burst = 0
    for k in range(n):
        awaited = k >= idle_until and not mon.reflex
        out["sr"].append(mon.success_rate)
        out["seq"].append(seq0 + k)
        out["awaited"].append(awaited)
        if k == reset_at:
            mon.reset()  # a scenario restart: the window full again
        if not awaited:
            out["truth"].append(-1)
            reflex_left -= 1
            if mon.reflex and reflex_left <= 0:
                mon.recover()
            continue
        if burst == 0 and rng.random() < 0.005:
            burst = int(rng.integers(2, 8)) if k < n // 2 else 0
        if k == n // 2:
            burst = CONSECUTIVE_MISS_LIMIT  # into the reflex
        hit = burst == 0 and rng.random() > 0.005
        burst = max(0, burst - 1)
        if hit:
            mon.hit(300_000)
        elif mon.miss(k):
            reflex_left = 50
        out["truth"].append(1 if hit else 0)
    return out


def test_the_robot_s_outcome_per_state_is_read_back_from_its_success_rate() -> None:
    """Against the robot's own deadline monitor: every outcome given is the monitor's, the
    window is known nearly everywhere, and a state missing from the recording or a counter
    reset leaves only the states up to the next full window unknown."""
    rng = np.random.default_rng(7)
    a = _robot_run(rng, 3000, reset_at=2200)
    b = _robot_run(rng, 800, reset_at=-1)  # the robot restarted: seq from 0 again
    del a["sr"][1200], a["seq"][1200], a["awaited"][1200], a["truth"][1200]  # not recorded
    sr = np.array(a["sr"] + b["sr"])
    seq = np.array(a["seq"] + b["seq"], np.int64)
    epoch = np.array([0] * len(a["seq"]) + [1] * len(b["seq"]), np.int64)
    awaited = np.array(a["awaited"] + b["awaited"])
    truth = np.array(a["truth"] + b["truth"], np.int8)
    got = timeline.robot_outcomes(sr, seq, epoch, awaited)
    known = got >= 0
    assert np.array_equal(got[known], truth[known])
    assert np.count_nonzero(truth == 0) > 50  # misses there were to find: all of them found
    assert np.count_nonzero(known & (truth == 0)) == np.count_nonzero(truth == 0)
    assert not known[~awaited].any()
    # unknown among the awaited: the state before the unrecorded one, the one whose cycle
    # the reset overwrote, and each run's last (no next rate to read)
    n_a = len(a["seq"])
    assert set(np.flatnonzero(awaited & ~known)) == {1199, 2199, n_a - 1, len(seq) - 1}


def test_the_robot_s_own_misses_are_split_by_what_the_controller_did(recording: Path) -> None:
    """The script's success rates are the robot's monitor's: it missed the late, the never
    answered and one state answered in time (the answer arrived after its deadline)."""
    tl = timeline.load(recording)
    first = tl.state_epoch == 0
    expected = [-1 if q in IDLE or q in REFLEX else 0 if q in ROBOT_MISSED else 1 for q in range(40)]
    assert tl.robot_outcome[first].tolist() == expected
    assert tl.robot_outcome[~first].tolist() == [1] * 9 + [-1]  # the last state: no next rate
    m = timeline.summarise(tl)["robot_missed"]
    assert (m["missed"], m["answered_late"], m["never_answered"], m["answered_in_time"]) == (11, 2, 8, 1)
    assert m["known"] == 31 + 9 and m["taken_though_sent_late"] == 0
    assert m["answer_us_in_time_missed"]["max"] == 300.0
    rows = timeline.window(tl, (T0 + ARRIVED_LATE * MS - tl.start_ns) * 1e-9, 1.5, 1.5)
    verdicts = [(r["tick"], r["status"], r["robot"]) for r in rows if r["kind"] == "state"]
    assert verdicts == [(24, "in time", "hit"), (25, "in time", "missed"), (26, "in time", "hit")]
