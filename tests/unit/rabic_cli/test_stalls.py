"""The machine-stall figures of `rabic bench loop` (rabic_cli.bench.stalls): the period
arithmetic, and a real spinner that must see a CPU taken from it."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys

import pytest

from rabic_cli.bench.stalls import (
    Observed,
    Observers,
    measure_stalls,
    miss_coincidence,
    miss_runs,
    periodicity,
    stalled_periods,
    summarize,
    trips_in_loop,
)

MS = 1_000_000


def test_a_stall_counts_every_period_it_overlaps() -> None:
    gaps = [
        (10 * MS + 900_000, 600_000),  # 10.9-11.5 ms: periods 10 and 11
        (20 * MS + 100_000, 300_000),  # shorter than the 500 µs stall: not counted
        (30 * MS, 2_500_000),  # 30-32.5 ms: periods 30, 31, 32
    ]
    assert stalled_periods(gaps, 500_000) == {10, 11, 30, 31, 32}


def test_stalls_on_two_cpus_in_one_period_count_once() -> None:
    out = summarize(
        {0: [(5 * MS + 100_000, 700_000)], 1: [(5 * MS + 200_000, 600_000), (7 * MS, 100_000)]},
        {0: 1000 * MS, 1: 1000 * MS},
        rt=True,
        iterations_by_cpu={0: 9_993_000, 1: 9_993_000},
    )
    assert out["stalled_periods"] == 1
    assert out["stalled_period_rate"] == pytest.approx(1e-3)
    cpu1 = out["cpus"]["1"]
    assert cpu1["per_minute_ge_us"]["50"] == pytest.approx(2 * 60)  # 2 gaps in 1 s
    assert cpu1["per_minute_ge_us"]["500"] == pytest.approx(60)
    assert cpu1["max_us"] == 600.0
    assert cpu1["lost_fraction"] == pytest.approx(0.7e-3)
    assert cpu1["iterations_per_us"] == pytest.approx(10.0)  # over the 999.3 ms not lost
    assert out["cpus"]["0"]["iterations_per_us"] == pytest.approx(9_993_000 / 999_300, abs=1e-3)


def test_nothing_spun_gives_no_rates() -> None:
    out = summarize({0: []}, {0: 0}, rt=False)
    assert out["stalled_period_rate"] is None
    assert out["cpus"]["0"]["lost_fraction"] is None


def test_stalls_on_a_host_grid_are_found_and_random_ones_are_not() -> None:
    rng = random.Random(7)
    host = 99_996_300  # a 100 ms period on a clock 37 ppm off ours
    on_grid = [k * host + 27 * MS + rng.randrange(-MS, MS) for k in rng.sample(range(400), 120)]
    noise = [rng.randrange(0, 400 * host) for _ in range(30)]
    p = periodicity(on_grid + noise)
    assert p is not None and p["stalls"] == 150
    assert abs(p["period_ms"] - host / MS) < 0.002 and p["concentration"] > 0.7
    r = periodicity(noise * 5)
    assert r is not None and r["concentration"] < r["chance_level"] + 0.05
    assert periodicity(on_grid[:9]) is None
    assert (
        summarize({0: [(t, 600_000) for t in on_grid]}, {0: 400 * host}, rt=True)["periodicity"]["stalls"]
        == 120
    )


def test_misses_are_matched_with_the_stalls_in_their_cycle() -> None:
    seen = Observed(
        # wake-ups (grid time, lateness): stalls over [9.4, 10] ms on CPU 0, [49, 52] ms on CPU 1
        late_by_cpu={0: [(9 * MS + 400_000, 600_000)], 1: [(49 * MS, 3 * MS)]},
        wakeups=100,
        span_ns=(0, 100 * MS),
        rt=True,
    )
    misses = [
        10 * MS + 500_000,  # its cycle [9.5, 10.5] ms holds the first stall
        30 * MS,  # nothing in [29, 30] ms
        50 * MS,  # inside the second
        53 * MS,  # its cycle [52, 53] ms touches the second's end
        150 * MS,  # after the observed span: not counted
    ]
    out = miss_coincidence(misses, seen)
    assert out["misses_observed"] == 4
    assert out["misses_with_stall"] == 3
    assert out["share_of_misses"] == 0.75
    assert out["share_of_periods"] == pytest.approx((2 + 4) / 100)  # periods 9, 10 and 49-52
    assert out["late_wakeups_per_cpu"] == {"0": 1, "1": 1}


def test_a_loop_s_reflex_trips_are_its_runs_of_misses_each_told_apart() -> None:
    def run(start_ms: int, n: int) -> list[int]:
        return [start_ms * MS + i * MS for i in range(n)]

    misses = [*run(100, 20), 150 * MS, *run(300, 19), *run(500, 25)]
    assert miss_runs(misses, 20) == [(100 * MS, 119 * MS), (500 * MS, 524 * MS)]
    assert miss_runs(misses, 19) == [(100 * MS, 119 * MS), (300 * MS, 318 * MS), (500 * MS, 524 * MS)]
    assert miss_runs([], 20) == []
    seen = Observed(
        # a 12 ms stall of CPU 0 inside the first run; only a 3 ms one in the last
        late_by_cpu={0: [(105 * MS, 12 * MS)], 1: [(510 * MS, 3 * MS)]},
        wakeups=1000,
        span_ns=(0, 1000 * MS),
        rt=True,
    )
    out = trips_in_loop(misses, seen)
    assert out["trips"] == 2 and out["trips_during_machine_stall"] == 1
    assert out["trip_detail"] == [
        {"misses_ms": 20.0, "stalls": [[0, 12.0]]},
        {"misses_ms": 25.0, "stalls": []},
    ]


def test_no_misses_gives_no_share() -> None:
    seen = Observed(late_by_cpu={0: []}, wakeups=1000, span_ns=(0, 1000 * MS), rt=True)
    out = miss_coincidence([], seen)
    assert out["share_of_misses"] is None and out["share_of_periods"] == 0.0


def test_the_stalls_overlapping_a_window_are_listed_oldest_first() -> None:
    seen = Observed(
        # stalls [8, 20] ms and [40, 40.3] ms on CPU 0, [25, 37] ms on CPU 1
        late_by_cpu={0: [(8 * MS, 12 * MS), (40 * MS, 300_000)], 1: [(25 * MS, 12 * MS)]},
        wakeups=100,
        span_ns=(0, 100 * MS),
        rt=True,
    )
    assert seen.stalls_between(19 * MS, 30 * MS) == [(0, 8 * MS, 12 * MS), (1, 25 * MS, 12 * MS)]
    assert seen.stalls_between(30 * MS, 50 * MS) == [(1, 25 * MS, 12 * MS), (0, 40 * MS, 300_000)]
    assert seen.stalls_between(30 * MS, 50 * MS, min_ns=10 * MS) == [(1, 25 * MS, 12 * MS)]
    assert seen.stalls_between(21 * MS, 24 * MS) == []  # between the stalls
    assert seen.stalls_between(50 * MS, 60 * MS) == []


def _can_use_fifo() -> bool:
    try:
        param = os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, param)
    except (OSError, AttributeError):
        return False
    return True


HOG = """
import os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(90))  # above the spinner's 80
t_end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < t_end:
    time.sleep(0.05)
    t = time.monotonic_ns() + 3_000_000
    while time.monotonic_ns() < t:  # take the CPU for 3 ms
        pass
"""


@pytest.mark.skipif(not _can_use_fifo(), reason="needs SCHED_FIFO (root or CAP_SYS_NICE)")
def test_the_spinner_sees_a_cpu_taken_from_it() -> None:
    """A higher-priority process takes CPU 0 for 3 ms every ~53 ms: the spinner on CPU 0 must
    count those stalls (≥ 2 ms each, about 19 a second) and the stalled periods with them."""
    hog = subprocess.Popen([sys.executable, "-c", HOG, "0", "60"])
    try:
        out = measure_stalls(1.5, cpus=[0], rt=True)
        assert hog.poll() is None  # it ran through the whole measurement
    finally:
        hog.kill()
        hog.wait(timeout=30)
    assert out["rt"] is True
    cpu0 = out["cpus"]["0"]
    assert cpu0["spun_s"] == pytest.approx(1.5, abs=0.3)
    assert cpu0["max_us"] >= 2000
    assert cpu0["iterations_per_us"] > 0.5  # a Python clock-read loop does ~5-15 per µs
    assert cpu0["per_minute_ge_us"]["2000"] >= 5 * 40  # ≥ 5 a second of the ~19 (generous)
    assert out["stalled_period_rate"] >= 0.02  # ≥ 3 periods per stall, ~19 a second: ~6 %


@pytest.mark.skipif(not _can_use_fifo(), reason="needs SCHED_FIFO (root or CAP_SYS_NICE)")
def test_the_observer_sees_a_cpu_taken_from_it() -> None:
    """The same hog, now above the observers too (priority 95): the observer on CPU 0 wakes
    up late by up to its 3 ms about 19 times a second; CPU 1 is left alone."""
    hog = subprocess.Popen([sys.executable, "-c", HOG.replace("param(90)", "param(95)"), "0", "60"])
    try:
        seen = Observers(1.5, cpus=[0]).result()
        assert hog.poll() is None
    finally:
        hog.kill()
        hog.wait(timeout=30)
    assert seen.rt
    assert 1200 <= seen.wakeups <= 1600
    late = seen.late_by_cpu[0]
    assert len(late) >= 5 * 1.5  # ≥ 5 a second of the ~19 (generous)
    assert max(lateness for _, lateness in late) >= 1_500_000
    t0, t1 = seen.span_ns
    assert 1.3e9 <= t1 - t0 <= 1.6e9


HOG_TIMED = """
import json, os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(95))  # above the observers' 90
busy = []
t_end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < t_end:
    time.sleep(0.05)
    a = time.monotonic_ns()
    while time.monotonic_ns() < a + 3_000_000:  # take the CPU for 3 ms
        pass
    busy.append((a, time.monotonic_ns()))
print(json.dumps(busy))
"""


@pytest.mark.skipif(not _can_use_fifo(), reason="needs SCHED_FIFO (root or CAP_SYS_NICE)")
def test_an_observed_stall_lies_where_the_cpu_was_taken() -> None:
    """The stalls the observer reports, ``[start, start + length]``, start inside one of the
    hog's own busy intervals (it logs them) and end when it ended or later: the observer was
    due while the hog ran and woke when it stopped. Read as ``[t - lateness, t]``, every one
    would start ≥ 1 ms before the hog did and end before it stopped. Most, not all: a stall
    of the machine itself may lengthen one or come alone (≥ 1.5 ms: a few a minute here)."""
    hog = subprocess.Popen([sys.executable, "-c", HOG_TIMED, "0", "2.5"], stdout=subprocess.PIPE, text=True)
    try:
        seen = Observers(1.5, cpus=[0]).result()
        out, _ = hog.communicate(timeout=60)
    finally:
        hog.kill()
        hog.wait(timeout=30)
    busy = [(int(a), int(b)) for a, b in json.loads(out)]
    t0, t1 = seen.span_ns
    stalls = seen.stalls_between(t0, t1, min_ns=1_500_000)
    assert len(stalls) >= 5  # of the ~28 the hog made in the observed 1.5 s (generous)
    slack = 300_000  # the observer's own wake-up latency [ns]

    def in_hog(start: int, length: int) -> bool:
        return any(a - slack <= start <= b and start + length >= b - slack for a, b in busy)

    outside = [(start, length) for _, start, length in stalls if not in_hog(start, length)]
    assert len(outside) <= 0.2 * len(stalls), (len(stalls), outside[:5])


@pytest.mark.skipif(not _can_use_fifo(), reason="needs SCHED_FIFO (root or CAP_SYS_NICE)")
def test_observers_stopped_early_report_what_they_saw() -> None:
    """Observers asked for a minute and stopped after ~1 s end at once with that second's
    wake-ups, the hog's stalls on CPU 0 among them."""
    import time

    hog = subprocess.Popen([sys.executable, "-c", HOG.replace("param(90)", "param(95)"), "0", "60"])
    try:
        observers = Observers(60.0, cpus=[0])
        time.sleep(1.5)  # what they watch: a second and a half of the hog (not a wait on an event)
        t = time.monotonic()
        seen = observers.stop()
        stopped_in = time.monotonic() - t
    finally:
        hog.kill()
        hog.wait(timeout=30)
    assert stopped_in < 5.0
    assert seen.rt
    assert 200 <= seen.wakeups <= 1600  # the second after start-up, not the minute
    assert len(seen.late_by_cpu[0]) >= 3
    t0, t1 = seen.span_ns
    assert seen.stalls_between(t0, t1, min_ns=1_500_000)


REPORT_PROBE = """
import io, json, os
from rabic_cli.bench.stalls import write_report
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(90))
out = io.StringIO()
write_report({"gaps": [[1, 2]] * 3}, out)
print(json.dumps({"policy": os.sched_getscheduler(0), "text": out.getvalue()}))
"""


@pytest.mark.skipif(not _can_use_fifo(), reason="needs SCHED_FIFO (root or CAP_SYS_NICE)")
def test_a_report_is_written_at_normal_priority() -> None:
    """An observer at SCHED_FIFO 90 writes its report at SCHED_OTHER: encoded above the loop,
    a long run's report took the loop's CPU long enough to trip the reflex."""
    out = subprocess.run([sys.executable, "-c", REPORT_PROBE], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["policy"] == os.SCHED_OTHER
    assert json.loads(got["text"]) == {"gaps": [[1, 2]] * 3}
