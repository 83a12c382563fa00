"""Clocks for the 1 kHz loop: monotonic time, an absolute-deadline pacer, latency stats.

All times are ``time.monotonic_ns()`` (CLOCK_MONOTONIC, shared by every process on one
machine, so a send time from another local process can be compared with ours).

Waiting is hybrid: sleep until ``spin_ns`` before the deadline, then spin. The spin calls
``os.sched_yield()``, which releases the interpreter lock: a bare busy loop keeps it for
up to ``sys.getswitchinterval()`` (5 ms) and starves Zenoh's callback threads (measured
here: a 200 µs sleep in another thread returned 5.3 ms late with a bare spin, 0.09 ms late
with a yielding spin).
"""

from __future__ import annotations

import array
import os
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import ParameterError

DEFAULT_PERIOD_NS = 1_000_000
"""The control period [ns] (1 kHz)."""
DEFAULT_SPIN_NS = 300_000
"""Default spin margin [ns]: ``time.sleep`` overshoots by ~0.1 ms (median) to ~0.3 ms
(p99) on a loaded 2-core machine, so sleep ends this long before a deadline."""


def now_ns() -> int:
    """The monotonic clock [ns] (``time.monotonic_ns()``)."""
    return time.monotonic_ns()


def ns_to_us(duration_ns: int) -> float:
    """Convert a duration [ns] to [µs]."""
    return duration_ns * 1e-3


def wait_until(deadline_ns: int, spin_ns: int = DEFAULT_SPIN_NS, *, yield_cpu: bool = True) -> int:
    """Wait until the monotonic clock reaches ``deadline_ns``.

    Sleeps until ``spin_ns`` before the deadline, then spins on the clock.

    Args:
        deadline_ns: absolute monotonic deadline [ns].
        spin_ns: spin margin [ns]; 0 sleeps all the way (cheapest, least precise).
        yield_cpu: call ``os.sched_yield()`` while spinning (releases the interpreter lock
            so other Python threads run). ``False`` spins bare: only for single-threaded
            processes.

    Returns:
        Lateness [ns]: time of return minus the deadline (≥ 0; large if the deadline had
        already passed on entry).
    """
    remaining = deadline_ns - time.monotonic_ns()
    if remaining > spin_ns:
        time.sleep((remaining - spin_ns) * 1e-9)
    now = time.monotonic_ns()
    if yield_cpu:
        while now < deadline_ns:
            os.sched_yield()
            now = time.monotonic_ns()
    else:
        while now < deadline_ns:
            now = time.monotonic_ns()
    return now - deadline_ns


class Pacer:
    """Paces a loop on an absolute deadline grid ``t0 + k·period`` (no drift).

    Each :meth:`wait` waits for the next grid point and returns how late it woke. A late
    wake-up does not shift the grid. If a whole period or more was lost, the pacer skips
    the grid points already past (``skip_missed=True``, counted in :attr:`skipped`)
    instead of returning immediately several times in a row.

    Example:
        >>> pacer = Pacer(period_ns=1_000_000)
        >>> pacer.start()
        >>> for _ in range(3):
        ...     lateness_ns = pacer.wait()
    """

    __slots__ = (
        "_k",
        "_started",
        "_t0_ns",
        "period_ns",
        "skip_missed",
        "skipped",
        "spin_ns",
        "yield_cpu",
    )

    def __init__(
        self,
        period_ns: int = DEFAULT_PERIOD_NS,
        *,
        spin_ns: int = DEFAULT_SPIN_NS,
        yield_cpu: bool = True,
        skip_missed: bool = True,
    ) -> None:
        """Create a pacer (not started).

        Args:
            period_ns: grid period [ns], > 0.
            spin_ns: spin margin before each deadline [ns], in [0, period_ns].
            yield_cpu: yield the CPU while spinning (see :func:`wait_until`).
            skip_missed: skip grid points that passed during an overrun.

        Raises:
            ParameterError: a value is out of range.
        """
        if period_ns <= 0:
            raise ParameterError("period_ns", f"got {period_ns}", "an integer > 0 [ns]")
        if not 0 <= spin_ns <= period_ns:
            raise ParameterError("spin_ns", f"got {spin_ns}", f"0 <= spin_ns <= {period_ns} [ns]")
        self.period_ns = period_ns
        self.spin_ns = spin_ns
        self.yield_cpu = yield_cpu
        self.skip_missed = skip_missed
        self.skipped = 0
        self._t0_ns = 0
        self._k = 0
        self._started = False

    def start(self, t0_ns: int | None = None) -> None:
        """Anchor the grid at ``t0_ns`` (default: now) and reset the tick count."""
        self._t0_ns = time.monotonic_ns() if t0_ns is None else t0_ns
        self._k = 0
        self.skipped = 0
        self._started = True

    @property
    def t0_ns(self) -> int:
        """Grid origin [ns]."""
        return self._t0_ns

    @property
    def tick(self) -> int:
        """Index ``k`` of the last grid point waited for (0 right after :meth:`start`)."""
        return self._k

    def deadline_ns(self, k: int) -> int:
        """Absolute time of grid point ``k`` [ns]: ``t0 + k·period``."""
        return self._t0_ns + k * self.period_ns

    @property
    def next_deadline_ns(self) -> int:
        """The grid point the next :meth:`wait` waits for [ns]."""
        return self.deadline_ns(self._k + 1)

    def wait(self) -> int:
        """Wait for the next grid point (starting the pacer now if needed).

        Returns:
            Lateness [ns] of the wake-up against that grid point.
        """
        if not self._started:
            self.start()
        self._k += 1
        deadline = self._t0_ns + self._k * self.period_ns
        lateness = wait_until(deadline, self.spin_ns, yield_cpu=self.yield_cpu)
        if self.skip_missed and lateness >= self.period_ns:
            lost = lateness // self.period_ns
            self._k += lost
            self.skipped += lost
        return lateness


@dataclass(frozen=True, slots=True)
class LatencySummary:
    """Percentiles of a latency sample window, all in [µs].

    Attributes:
        count: samples in the window (0: every figure is 0).
        p50_us, p90_us, p99_us, p999_us: percentiles (linear interpolation).
        max_us: largest sample.
    """

    count: int = 0
    p50_us: float = 0.0
    p90_us: float = 0.0
    p99_us: float = 0.0
    p999_us: float = 0.0
    max_us: float = 0.0

    def as_dict(self, digits: int = 1) -> dict[str, float]:
        """``{"count", "p50", "p90", "p99", "p999", "max"}``, rounded to ``digits`` (the
        benchmarks' JSON)."""
        return {
            "count": self.count,
            "p50": round(self.p50_us, digits),
            "p90": round(self.p90_us, digits),
            "p99": round(self.p99_us, digits),
            "p999": round(self.p999_us, digits),
            "max": round(self.max_us, digits),
        }


_QUANTILES = tuple(p / 100.0 for p in (50.0, 90.0, 99.0, 99.9))  # as np.percentile makes them


def _quantile_of_sorted(s: NDArray[np.float64], q: float) -> float:
    """``np.percentile(s, 100 q)`` (its default, linear method, to the last bit) of sorted ``s``."""
    h = (s.size - 1) * q
    lo = int(h)
    t = h - lo
    a = float(s[lo])
    b = float(s[min(lo + 1, s.size - 1)])
    d = b - a
    return b - d * (1.0 - t) if t >= 0.5 else a + d * t


def _summary_of_sorted(s: NDArray[np.float64]) -> LatencySummary:
    p50, p90, p99, p999 = (_quantile_of_sorted(s, q) for q in _QUANTILES)
    return LatencySummary(
        count=int(s.size), p50_us=p50, p90_us=p90, p99_us=p99, p999_us=p999, max_us=float(s[-1])
    )


def summarize_us(samples_us: NDArray[np.float64] | list[float]) -> LatencySummary:
    """Percentiles (linear interpolation, as ``np.percentile``) and maximum of latency
    samples [µs] (not NaN)."""
    window = np.sort(np.asarray(samples_us, dtype=np.float64), axis=None)
    if window.size == 0:
        return LatencySummary()
    return _summary_of_sorted(window)


class LatencyStats:
    """A ring buffer of latency samples [µs] with percentiles computed on demand.

    Adding a sample writes into a preallocated buffer (no container growth, no numpy
    call); :meth:`summary` does the numpy work and is meant for ~10 Hz reporting. It runs
    on the robot's loop thread (the health message), so it sorts a copy in a buffer of its
    own and reads the percentiles off it: ~15 µs for 2 000 samples here, where
    ``np.percentile`` took 70 µs alone and the loop's health message ~460 µs (p50, both
    windows and the put, measured in the emulator under ``rabic bench loop``).
    """

    __slots__ = ("_buf", "_capacity", "_next", "_scratch", "_total")

    def __init__(self, capacity: int = 10_000) -> None:
        """Create an empty window.

        Args:
            capacity: number of most recent samples kept, > 0 (10 000 = 10 s at 1 kHz).

        Raises:
            ParameterError: capacity is not positive.
        """
        if capacity <= 0:
            raise ParameterError("capacity", f"got {capacity}", "an integer > 0")
        self._capacity = capacity
        self._buf = array.array("d", bytes(8 * capacity))
        self._scratch: NDArray[np.float64] | None = None  # for summary(), made at its first call
        self._next = 0
        self._total = 0

    def add_us(self, sample_us: float) -> None:
        """Record one sample [µs]."""
        self._buf[self._next] = sample_us
        self._next += 1
        if self._next == self._capacity:
            self._next = 0
        self._total += 1

    def add_ns(self, sample_ns: int) -> None:
        """Record one sample given in [ns]."""
        self.add_us(sample_ns * 1e-3)

    @property
    def total(self) -> int:
        """Samples recorded since creation or :meth:`clear` (including overwritten ones)."""
        return self._total

    def __len__(self) -> int:
        """Samples currently in the window."""
        return min(self._total, self._capacity)

    def clear(self) -> None:
        """Forget all samples."""
        self._next = 0
        self._total = 0

    def samples(self) -> list[float]:
        """The samples in the window [µs], oldest first."""
        n = len(self)
        if self._total <= self._capacity:
            return list(self._buf[:n])
        return list(self._buf[self._next :]) + list(self._buf[: self._next])

    def summary(self) -> LatencySummary:
        """Percentiles over the samples in the window (as :func:`summarize_us`)."""
        n = len(self)
        if n == 0:
            return LatencySummary()
        if self._scratch is None:
            self._scratch = np.empty(self._capacity, dtype=np.float64)
        s = self._scratch[:n]
        np.copyto(s, np.frombuffer(self._buf, dtype=np.float64, count=n))
        s.sort()
        return _summary_of_sorted(s)
