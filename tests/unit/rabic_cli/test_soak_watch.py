"""`rabic bench soak`'s bookkeeping without processes: the health counters carried across
scenario restarts, the per-row peaks of the estimates, the recording followed while it is
written, and the summary's RSS growth and drift."""

from __future__ import annotations

import dataclasses
import io
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rabic_cli.bench.soak import add_observed_stalls, observed_summary
from rabic_cli.bench.soak_report import drift, rss_growth
from rabic_cli.bench.soak_watch import EstimatePeaks, HealthTally, ProcessSampler, RecordingTail, SeqCount
from rabic_cli.bench.stalls import Observed
from rabic_contract.clock import LatencySummary
from rabic_contract.codec import encode_health, encode_state, encode_telemetry
from rabic_contract.messages import HealthMsg, StateMsg, TelemetryMsg
from rabic_contract.robot import RobotState
from rabic_recorder.recorder import RecordingWriter, _Decoded

BASE = HealthMsg(
    robot_id="wmm",
    seq=0,
    t_send_ns=0,
    tick=0,
    cycles=0,
    misses=0,
    stale=0,
    rejected={},
    consecutive_misses=0,
    consecutive_misses_max=0,
    success_rate=1.0,
    success_rate_min=1.0,
    rtt_us=LatencySummary(count=10, p50_us=300.0, p90_us=400.0, p99_us=500.0, p999_us=600.0, max_us=700.0),
    jitter_us=LatencySummary(),
    reflex=False,
    reflex_reason="",
    mode="move",
    lease_holder="rabic@wmm",
)


def _health(**kw: object) -> bytes:
    return encode_health(dataclasses.replace(BASE, **kw))  # type: ignore[arg-type]


def test_counters_carry_over_a_restart_and_rows_difference_them() -> None:
    t = HealthTally()
    t.on_payload(_health(seq=1, cycles=1000, misses=2))
    assert t.take_row()["cycles"] == 1000
    t.on_payload(_health(seq=2, cycles=6400, misses=5, consecutive_misses_max=3, success_rate_min=0.97))
    t.on_payload(_health(seq=3, cycles=50, misses=1))  # restart_scenario zeroed the counters
    t.on_payload(_health(seq=4, cycles=150, misses=1, reflex=True, reflex_reason="x"))
    row = t.take_row()
    assert (row["cycles"], row["misses"]) == (6400 - 1000 + 150, 5 - 2 + 1)
    assert row["consecutive_misses_max"] == 3 and row["success_rate_min"] == 0.97
    assert row["reflex_trips"] == 1 and row["reflex_now"] is True
    assert t.restarts == 1 and t.totals() == (6550, 6)


def test_a_row_shows_only_new_extremes_of_the_robots_running_figures() -> None:
    t = HealthTally()
    t.on_payload(_health(seq=1, cycles=100, consecutive_misses_max=7, success_rate_min=0.9))
    t.take_row()
    t.on_payload(
        _health(seq=2, cycles=200, consecutive_misses_max=7, success_rate_min=0.9, rtt_us=BASE.rtt_us)
    )
    row = t.take_row()
    assert row["consecutive_misses_max"] == 0 and row["success_rate_min"] == 1.0  # earlier row's
    assert row["rtt_us"] == {"p50": 300.0, "p99": 500.0, "max": 700.0}


def test_a_row_takes_the_robots_figures_since_its_previous_message_when_sent() -> None:
    t = HealthTally()
    t.on_payload(_health(seq=1, cycles=100, consecutive_misses_max=7, success_rate_min=0.9))
    t.take_row()
    t.on_payload(  # a dip to 0.93 and a run of 2 between two messages: no new running extreme
        _health(
            seq=2,
            cycles=200,
            consecutive_misses_max=7,
            success_rate_min=0.9,
            success_rate_min_recent=0.93,
            consecutive_misses_max_recent=2,
        )
    )
    row = t.take_row()
    assert row["consecutive_misses_max"] == 2 and row["success_rate_min"] == 0.93


def test_estimate_peaks_per_joint_over_a_row() -> None:
    p = EstimatePeaks()
    for sign, scale in ((1.0, 1.0), (-1.0, 3.0)):
        phi = sign * scale * np.array([[0.1, -0.2], [0.05, 0.0]])
        zero = np.zeros(2)
        msg = TelemetryMsg(
            controller_id="c",
            seq=1,
            t_send_ns=1,
            controller="rabic",
            params_name="D",
            tick=1,
            time_s=0.0,
            theta_d_rad=zero,
            e_rad=zero,
            tau_Nm=zero,
            theta_r_rad=zero,
            xi1=zero,
            xi2=zero,
            z=zero,
            phi_hat=phi,
            psi_hat=scale * np.array([0.1, 0.2]),
        )
        p.on_payload(encode_telemetry(msg))
    row = p.take_row()
    assert row["phi_abs_max"] == [0.6, 0.15] and row["psi_max"] == [0.3, 0.6]
    assert row["telemetry_messages"] == 2
    assert p.take_row()["phi_abs_max"] is None


def test_seq_count_published_over_the_recorded_span() -> None:
    c = SeqCount()
    for s in (10, 11, 13, 14):
        c.add(s)
    assert c.as_dict() == {"recorded": 4, "published": 5, "lost": 1}
    c.add(0)  # the sender restarted
    c.add(1)
    assert c.published == 5 + 2 and c.restarts == 1


def test_the_tail_counts_what_is_flushed_and_nothing_twice(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    buf = io.BytesIO()  # copied to disk at chosen moments, as the recorder's file grows
    w = RecordingWriter(buf, "fr3", chunk_s=1.0, chunk_size=1 << 20)
    state = RobotState(7)
    tail = RecordingTail(path)

    def write_states(seqs: range) -> None:
        for seq in seqs:
            payload = encode_state(StateMsg("fr3", seq, seq, state))
            w.write("state", payload, seq, _Decoded(seq, seq, "fr3"))

    write_states(range(0, 50))
    path.write_bytes(buf.getvalue())  # nothing flushed yet: header and metadata only
    tail.poll()
    assert tail.kinds["state"].count == 0
    w.maybe_flush(time.monotonic_ns() + 2_000_000_000)  # a chunk_s later: closes the chunk
    write_states(range(50, 60))
    path.write_bytes(buf.getvalue()[:-3])  # and a partial record at the end
    tail.poll()
    assert tail.kinds["state"].as_dict() == {"recorded": 50, "published": 50, "lost": 0}
    write_states(range(61, 70))  # seq 60 was never sent
    w.finish({})
    path.write_bytes(buf.getvalue())
    tail.poll()
    tail.poll()
    assert tail.counts()["state"] == {"recorded": 69, "published": 70, "lost": 1}


def test_rss_growth_from_the_first_row_after_the_warm_up() -> None:
    rows = [{"t_end_s": 30.0 * (i + 1), "rss_MB": {"a": 100.0 + i, "b": None}} for i in range(4)]
    assert rss_growth(rows, 60.0) == {"a": 2.0, "b": None}
    assert rss_growth(rows[:2], 60.0) == {"a": None, "b": None}


def test_rss_floor_growth_reads_the_rows_floors_and_needs_them_in_every_row() -> None:
    rows = [
        {"t_end_s": 60.0 * (i + 1), "seconds": 60.0, "rss_MB": {"rec": end}, "rss_floor_MB": {"rec": floor}}
        for i, (end, floor) in enumerate(
            [(61.7, 52.0), (61.7, 58.6), (68.4, 58.7), (61.8, 58.9), (67.1, 58.8)]
        )
    ]
    assert rss_growth(rows, 60.0) == {"rec": 5.4}  # where each row's one reading fell
    # from the first row that starts after the warm-up: the first row's floor lies in it
    assert rss_growth(rows, 60.0, "rss_floor_MB") == {"rec": 0.2}
    del rows[3]["rss_floor_MB"]
    assert rss_growth(rows, 60.0, "rss_floor_MB") == {"rec": None}


# a process that holds 64 MB, says so, frees it on a line from us, and says so again
_BREATHER = """
import sys
buf = bytearray(64 << 20)
buf[::4096] = b"x" * len(buf[::4096])
print("big", flush=True)
sys.stdin.readline()
del buf
print("small", flush=True)
sys.stdin.readline()
"""


def test_a_row_keeps_the_floor_and_peak_of_the_readings_between_its_ends() -> None:
    """The memory a process held in the middle of a row shows in its peak, not in the
    reading at the row's end; the floor is what it kept."""
    child = subprocess.Popen(
        [sys.executable, "-c", _BREATHER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert child.stdin is not None and child.stdout is not None
    try:
        sampler = ProcessSampler()
        sampler.watch("p", child.pid, tree=False)
        sampler.start(time.monotonic_ns())
        assert child.stdout.readline().strip() == "big"
        sampler.sample_memory()
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.stdout.readline().strip() == "small"
        row = sampler.take_row(time.monotonic_ns())
        floor, peak, end = row["rss_floor_MB"]["p"], row["rss_peak_MB"]["p"], row["rss_MB"]["p"]
        assert peak - floor > 50.0, row
        assert end == floor, row
        nxt = sampler.take_row(time.monotonic_ns())  # a new row: the peak is not carried over
        assert nxt["rss_peak_MB"]["p"] - nxt["rss_floor_MB"]["p"] < 5.0, nxt
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.wait(10.0) == 0
        gone = sampler.take_row(time.monotonic_ns())
        assert gone["rss_floor_MB"]["p"] is None and gone["rss_MB"]["p"] is None
    finally:
        child.kill()
        child.wait(10.0)
        child.stdin.close()
        child.stdout.close()


def test_drift_compares_the_last_third_with_the_middle_third() -> None:
    rows = [{"k": [float(v), 1.0]} for v in (9, 1, 2, 2, 3, 2)]
    d = drift(rows, "k")
    assert d is not None
    assert d["middle_third_max"] == [2.0, 1.0] and d["last_third_max"] == [3.0, 1.0]
    assert d["ratio"] == [1.5, 1.0] and d["worst_ratio"] == 1.5


def test_a_soak_keeps_its_logs_next_to_its_figure_unless_told_where() -> None:
    from rabic_cli.bench.soak import SoakConfig

    assert SoakConfig(minutes=1, json_path="out/soak.json").logs_path == Path("out/soak-logs")
    assert SoakConfig(minutes=1, png_path=Path("f/a.png")).logs_path == Path("f/a-logs")
    assert SoakConfig(minutes=1).logs_path == Path("soak-fr3-logs")
    assert SoakConfig(minutes=1, logs=Path("/tmp/x")).logs_path == Path("/tmp/x")


def test_each_trip_is_kept_with_the_messages_around_it_and_told_apart() -> None:
    ms = 1_000_000
    t = HealthTally()
    t.on_payload(_health(seq=1, cycles=100, t_send_ns=1000 * ms, tick=1000))
    t.on_payload(_health(seq=2, cycles=200, t_send_ns=1100 * ms, tick=1100, reflex=True, reflex_reason="x"))
    t.on_payload(_health(seq=3, cycles=300, t_send_ns=1200 * ms, tick=1200, reflex=True, reflex_reason="x"))
    t.on_payload(_health(seq=4, cycles=400, t_send_ns=5000 * ms, tick=5000))
    t.on_payload(_health(seq=5, cycles=500, t_send_ns=5100 * ms, tick=5100, reflex=True, reflex_reason="x"))
    assert t.trips == [(1000 * ms, 1100 * ms, 1100), (5000 * ms, 5100 * ms, 5100)]  # rising edges only
    seen = Observed(
        # a 25 ms stall on CPU 0 just before the first trip, a 3 ms one on CPU 1 before the second
        late_by_cpu={0: [(1055 * ms, 25 * ms)], 1: [(5087 * ms, 3 * ms)]},  # (start, length)
        wakeups=6000,
        span_ns=(0, 6000 * ms),
        rt=True,
    )
    out = observed_summary(seen, t.trips, t0_ns=0)
    assert out["trips"] == 2 and out["trips_during_machine_stall"] == 1
    assert out["trip_detail"] == [
        {"t_s": 1.1, "tick": 1100, "stalls": [[0, 25.0]]},
        {"t_s": 5.1, "tick": 5100, "stalls": []},
    ]
    assert out["ge_ms_per_cpu"] == {"1": {"0": 1, "1": 1}, "10": {"0": 1, "1": 0}}
    assert out["max_ms_per_cpu"] == {"0": 25.0, "1": 3.0}
    rows = [{"t_end_s": 3.0, "seconds": 3.0}, {"t_end_s": 6.0, "seconds": 3.0}]
    add_observed_stalls(rows, 0, seen)
    assert [r["observed_stalls_ge_ms"] for r in rows] == [{"1": 1, "10": 1}, {"1": 1, "10": 0}]


def test_a_kernel_thread_counts_its_cpu_apart_and_no_memory() -> None:
    """kthreadd (pid 2 on Linux) stands for kdamond: its CPU in ``kernel_cpu_percent``,
    nothing of it among the processes' CPU or memory; without one, no such key."""
    plain = ProcessSampler()
    plain.watch("bench", os.getpid(), tree=False)
    plain.start(time.monotonic_ns())
    assert "kernel_cpu_percent" not in plain.take_row(time.monotonic_ns())
    sampler = ProcessSampler()
    sampler.watch("bench", os.getpid(), tree=False)
    sampler.watch_kernel_thread("kthreadd", 2)
    t0 = time.monotonic_ns()
    sampler.start(t0)
    row = sampler.take_row(t0 + 1_000_000_000)
    assert set(row["kernel_cpu_percent"]) == {"kthreadd"}, row
    assert 0.0 <= row["kernel_cpu_percent"]["kthreadd"] < 100.0, row
    assert set(row["cpu_percent"]) == set(row["rss_MB"]) == {"bench"}, row
