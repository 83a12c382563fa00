"""The pacer keeps an absolute deadline grid; latency stats give the right percentiles."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from rabic_contract.clock import (
    LatencyStats,
    LatencySummary,
    Pacer,
    now_ns,
    ns_to_us,
    summarize_us,
    wait_until,
)
from rabic_contract.errors import ParameterError

PERIOD_NS = 1_000_000


def spin_for(duration_ns: int) -> None:
    end = time.monotonic_ns() + duration_ns
    while time.monotonic_ns() < end:
        pass


def test_pacer_does_not_drift_over_500_ticks() -> None:
    """500 ticks of 1 ms with 0.3 ms of work each.

    On the absolute grid the loop ends at ``t0 + 500 ms`` plus only the *last* wake-up's
    lateness, however late the earlier ones were (a loaded machine makes them late). A
    pacer that sleeps one period after the work (relative timing) accumulates every
    lateness and the work: at least 500 x 0.3 ms = 150 ms more. The 50 ms slack covers
    a preemption between the last wake-up and the clock read.
    """
    pacer = Pacer(PERIOD_NS, spin_ns=200_000, skip_missed=False)
    pacer.start()
    late = 0
    for _ in range(500):
        late = pacer.wait()
        spin_for(300_000)
    woke_ns = pacer.t0_ns + 500 * PERIOD_NS + late  # when the last wait returned
    assert pacer.tick == 500
    assert pacer.deadline_ns(500) - pacer.t0_ns == 500 * PERIOD_NS
    assert woke_ns <= time.monotonic_ns() < woke_ns + 300_000 + 50 * PERIOD_NS


def test_pacer_is_never_early() -> None:
    pacer = Pacer(PERIOD_NS)
    pacer.start()
    for _ in range(200):
        deadline = pacer.next_deadline_ns
        late = pacer.wait()
        assert late >= 0
        assert time.monotonic_ns() >= deadline


def test_pacer_skips_grid_points_lost_in_an_overrun() -> None:
    pacer = Pacer(PERIOD_NS)
    pacer.start()
    pacer.wait()
    skipped_before = pacer.skipped
    deadline = pacer.next_deadline_ns
    time.sleep(0.0035)  # lose at least 3 whole periods
    late = pacer.wait()
    assert late >= 2 * PERIOD_NS
    assert pacer.skipped - skipped_before == late // PERIOD_NS >= 2
    # the next deadline is the first grid point after the late wake-up
    woke_ns = deadline + late
    assert woke_ns < pacer.next_deadline_ns <= woke_ns + PERIOD_NS
    assert (pacer.next_deadline_ns - pacer.t0_ns) % PERIOD_NS == 0


def test_pacer_can_catch_up_instead_of_skipping() -> None:
    pacer = Pacer(PERIOD_NS, skip_missed=False)
    pacer.start()
    time.sleep(0.005)
    lates = [pacer.wait() for _ in range(3)]  # all three deadlines already passed
    assert all(late > 0 for late in lates)
    assert pacer.skipped == 0
    assert pacer.tick == 3


def test_pacer_starts_itself_and_validates() -> None:
    pacer = Pacer(PERIOD_NS)
    before = now_ns()
    pacer.wait()
    assert pacer.t0_ns >= before
    assert pacer.tick - pacer.skipped == 1
    assert ns_to_us(1500) == 1.5
    with pytest.raises(ParameterError):
        Pacer(0)
    with pytest.raises(ParameterError):
        Pacer(PERIOD_NS, spin_ns=-1)
    with pytest.raises(ParameterError):
        Pacer(PERIOD_NS, spin_ns=2 * PERIOD_NS)


@pytest.mark.parametrize("yield_cpu", [True, False])
@pytest.mark.parametrize("spin_ns", [0, 200_000, 2_000_000])
def test_wait_until_returns_at_or_after_the_deadline(spin_ns: int, yield_cpu: bool) -> None:
    deadline = now_ns() + 2_000_000
    late = wait_until(deadline, spin_ns, yield_cpu=yield_cpu)
    assert late >= 0
    assert now_ns() >= deadline


def test_wait_until_a_past_deadline_returns_its_lateness() -> None:
    deadline = now_ns() - 5_000_000
    assert wait_until(deadline) >= 5_000_000


def test_latency_stats_percentiles() -> None:
    stats = LatencyStats(capacity=1000)
    assert stats.summary() == LatencySummary()
    for x in range(1, 1001):
        stats.add_us(float(x))
    s = stats.summary()
    ref = np.arange(1, 1001, dtype=float)
    assert s.count == 1000
    assert s.p50_us == pytest.approx(np.percentile(ref, 50))
    assert s.p90_us == pytest.approx(np.percentile(ref, 90))
    assert s.p99_us == pytest.approx(np.percentile(ref, 99))
    assert s.p999_us == pytest.approx(np.percentile(ref, 99.9))
    assert s.max_us == 1000.0


def test_latency_stats_ring_keeps_the_latest_window() -> None:
    stats = LatencyStats(capacity=100)
    for x in range(250):
        stats.add_ns(x * 1000)
    s = stats.summary()
    assert len(stats) == 100
    assert stats.total == 250
    assert s.count == 100
    assert s.max_us == 249.0
    assert s.p50_us == pytest.approx(np.percentile(np.arange(150, 250), 50))
    stats.clear()
    assert len(stats) == 0
    assert stats.summary().count == 0
    with pytest.raises(ParameterError):
        LatencyStats(0)


def test_latency_stats_add_does_not_allocate() -> None:
    stats = LatencyStats(capacity=1000)
    samples = [float(x) for x in range(5000)]
    tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        for x in samples:
            stats.add_us(x)
        after, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert after - before < 1024  # no growth with the number of samples


@pytest.mark.parametrize("n", [1, 2, 3, 10, 999, 2000, 12345])
def test_percentiles_are_numpys_to_the_last_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    for x in (rng.lognormal(5.0, 1.0, n), np.round(rng.uniform(200.0, 900.0, n))):
        ref = [*np.percentile(x, [50.0, 90.0, 99.0, 99.9]).tolist(), float(x.max())]
        s = summarize_us(x)
        assert [s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us] == ref
        stats = LatencyStats(capacity=max(1, n // 2))  # the ring keeps the newest half
        for v in x:
            stats.add_us(float(v))
        w = x[-len(stats) :]
        r = stats.summary()
        assert [r.p50_us, r.p90_us, r.p99_us, r.p999_us, r.max_us] == (
            [*np.percentile(w, [50.0, 90.0, 99.0, 99.9]).tolist(), float(w.max())]
        )
        assert stats.summary() == r, "a second call reads the same window"
