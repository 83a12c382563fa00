"""The machine's own floor for a 1 kHz loop: how often each CPU is taken away from a
real-time thread that wants it all the time.

One process per CPU, pinned to it, spins reading the monotonic clock at ``SCHED_FIFO``
(above the loop's threads) and records every gap between two consecutive readings longer
than a few microseconds: time in which the CPU ran something else: an interrupt, the
kernel, or, on a virtual machine, the host (a vCPU preempted by the host or held in a VM
exit; the guest's ``steal`` counter sees only part of it). Nothing in the guest at a lower
priority can cause a gap, so with nothing else running the gaps are what the machine
costs any real-time loop, whatever its language or transport.

The spin runs in bursts of :data:`BURST_NS` separated by :data:`REST_NS` of sleep:
Linux's real-time throttling (``sched_rt_runtime_us``, 950 ms per second by default) would
otherwise take the CPU for 50 ms each second, which is the kernel protecting itself, not
a stall. The rests are not measured.

A stall of at least :data:`STALL_US` leaves a 1 ms period less time than the loop's round
trip and physics step need (≥ ~450 µs on the machines this project runs on), so a 1 ms
period that such a stall overlaps, on either loop CPU, is one the loop is likely to miss:
``stalled_period_rate``, the fraction of such periods, is about the miss rate the machine
alone causes a 1 kHz loop (a stall costs the period only when it falls in the part of the
cycle the loop needs, so the loop's own miss rate comes out near it, not exactly at it).

The spinners need the CPUs to themselves, so they run before or after the loop, and the
machine changes from one minute to the next. :func:`start_observers` watches *during* the
loop instead: one process per CPU at ``SCHED_FIFO`` :data:`OBSERVE_PRIORITY` (above the
loop) wakes on the absolute 1 ms grid and notes every wake-up at least :data:`LATE_NS` late,
a CPU that was not available for that long; :func:`miss_coincidence` then counts how many
of the loop's misses had such a stall in their cycle, against how many cycles had one at
all. It costs each CPU ~2 % and can delay a loop thread by a wake-up (~20 µs), so it is
opt-in (``rabic bench loop --observe-stalls``).

:func:`measure_stalls` runs the spinners; ``python -m rabic_cli.bench.stalls CPU SECONDS
[--rt] [--observe]`` is one spinner or observer (JSON on stdout).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

BURST_NS = 20_000_000
"""Spin this long between rests [ns] (duty cycle 20/22 ≈ 91 % < the 95 % RT limit)."""
REST_NS = 2_000_000
"""Sleep this long between bursts [ns]."""
RECORD_NS = 20_000
"""Gaps of at least this much are recorded [ns] (a clock read costs ~0.1 µs)."""
STALL_US = 500.0
"""A stall this long or longer likely costs the 1 ms loop its period [µs]."""
THRESHOLDS_US = (50.0, 200.0, 500.0, 1000.0, 2000.0)
"""Stalls counted per minute at each of these lengths or longer [µs]."""
SPIN_PRIORITY = 80
"""SCHED_FIFO priority of the spinners: above the loop's threads (50 and 60)."""
PERIOD_NS = 1_000_000
OBSERVE_PRIORITY = 90
"""SCHED_FIFO priority of the observers: above the loop's threads and the spinners."""
LATE_NS = 250_000
"""An observer's wake-up this late or later is a stall [ns] (its own wake-up: ~20-60 µs)."""


def spin(seconds: float, record_ns: int = RECORD_NS) -> tuple[list[tuple[int, int]], int, int]:
    """Spin on the calling thread's CPU for ``seconds``; returns the gaps ``(start [ns],
    length [ns])`` of at least ``record_ns``, the time spun [ns] and the loop's iterations
    (a speed figure: the same interpreter on a CPU that the host slows down iterates less)."""
    now = time.monotonic_ns
    gaps: list[tuple[int, int]] = []
    add = gaps.append
    spun = 0
    iterations = 0
    t_end = now() + int(seconds * 1e9)
    while True:
        t0 = prev = now()
        t_burst = t0 + BURST_NS
        n = 0
        while prev < t_burst:
            t = now()
            n += 1
            if t - prev >= record_ns:
                add((prev, t - prev))
            prev = t
        spun += prev - t0
        iterations += n
        if prev >= t_end:
            return gaps, spun, iterations
        time.sleep(REST_NS * 1e-9)


REFLEX_STALL_NS = 10_000_000
"""A CPU unavailable this long, to an observer above the loop, is a machine stall that can
explain a communication reflex: half of the 20 cycles without a command that trip it (the
rest of the run is the command path catching up). Stalls this long are rare here (the
longest of the machine's ≥ 500 µs stalls measured by `rabic bench loop` were 6-8 ms)."""
TRIP_MARGIN_NS = 30_000_000
"""The miss run that trips a reflex starts ~20 ms before the trip, which lies between two
health messages: :func:`stalls_at_trip` looks from this long before the last health message
without the reflex."""

_STOP = [False]
"""Set by SIGTERM in an observer process: :func:`observe` ends at its next wake-up."""


def observe(seconds: float, late_ns: int = LATE_NS) -> tuple[list[tuple[int, int]], int, int, int]:
    """Wake on the absolute 1 ms grid for ``seconds`` (or until :data:`_STOP` is set);
    returns the wake-ups at least ``late_ns`` late as ``(grid time [ns], lateness [ns])``, the
    number of wake-ups, and the first and last grid time [ns]. A late wake-up is a stall
    from its grid time to the wake-up, ``[t, t + lateness]``: the observer was due at ``t``
    and got its CPU only then (the same ``(start, length)`` as a spinner's gaps)."""
    now = time.monotonic_ns
    late: list[tuple[int, int]] = []
    t = t_first = now() + PERIOD_NS
    t_end = t + int(seconds * 1e9)
    n = 0
    stop = _STOP
    while t < t_end and not stop[0]:
        d = t - now()
        if d > 0:
            time.sleep(d * 1e-9)
        lateness = now() - t
        n += 1
        if lateness >= late_ns:
            late.append((t, lateness))
        t += PERIOD_NS
        if lateness > PERIOD_NS:  # skip the periods slept through instead of bursting
            t += (lateness // PERIOD_NS) * PERIOD_NS
    return late, n, t_first, t - PERIOD_NS


def stalled_periods(gaps: Iterable[tuple[int, int]], stall_ns: int, period_ns: int = PERIOD_NS) -> set[int]:
    """Indices of the ``period_ns`` periods (on the absolute monotonic grid) that a gap of at
    least ``stall_ns`` overlaps."""
    out: set[int] = set()
    for start, length in gaps:
        if length >= stall_ns:
            out.update(range(start // period_ns, (start + length) // period_ns + 1))
    return out


HOST_PERIOD_NS = (99_000_000, 101_000_000)
"""Where :func:`periodicity` looks for a period of the stalls [ns]: around 100 ms, the
default period of Linux's CFS bandwidth control (``cpu.cfs_period_us``), by which a host
caps the CPU time of a VM's vCPUs (or a container's threads), and a common period of
kernel timers. Measured here, such a grid ran ~25 ppm off CLOCK_MONOTONIC (as did the
guest's own real-time throttling timer), so the search is fine-grained rather than at
exactly 100 ms."""


def periodicity(
    starts_ns: Sequence[int], search_ns: tuple[int, int] = HOST_PERIOD_NS
) -> dict[str, Any] | None:
    """Whether stalls keep to a fixed phase of one period: for each trial period in
    ``search_ns`` (in steps small enough that the phase drifts < 0.5 ms from the first
    stall to the last), the mean resultant length R of the stalls' phases (1: all at one
    phase; for n stalls at random phases the largest R over K trials is about
    sqrt(ln K / n)). Returns the best period, its R, n and that chance level; None with
    fewer than 10 stalls.

    Measured on this project's 2-core VM, 40 s of two bare spinners (without this module's
    rests), no other process: 93 stalls of 0.5–10 ms, R = 0.91 at 99.998 ms (chance 0.28;
    on a 1 s period 0.11), nearly all within a few ms of one phase; the other 80 gaps were
    the kernel's real-time throttling (~50 ms each second). Something takes the CPUs on a
    10 Hz grid: the host or a guest kernel timer, not told apart from inside. Under a
    soak, the robot's slow ticks (a command at or after its deadline) kept to such a grid
    too.
    """
    import numpy as np  # not in the spinner's import path

    t = np.asarray(starts_ns, dtype=np.int64)
    if t.size < 10:
        return None
    n = int(t.size)
    t = t - t.min()
    lo, hi = search_ns
    step = max(1, int(0.5e6 * lo / max(int(t.max()), 1)))  # drift over the span ≤ 0.5 ms a step
    periods = np.arange(lo, hi + 1, step, dtype=np.int64)
    best_r, best_p = 0.0, 0
    for chunk in np.array_split(periods, max(1, len(periods) * n // 2_000_000 + 1)):
        phase = (t[None, :] % chunk[:, None]) / chunk[:, None] * (2.0 * np.pi)
        r = np.hypot(np.cos(phase).mean(axis=1), np.sin(phase).mean(axis=1))
        i = int(r.argmax())
        if r[i] > best_r:
            best_r, best_p = float(r[i]), int(chunk[i])
    return {
        "period_ms": round(best_p / 1e6, 5),
        "concentration": round(best_r, 3),
        "stalls": n,
        "chance_level": round(float(np.sqrt(np.log(len(periods)) / n)), 3),
    }


def summarize(
    gaps_by_cpu: Mapping[int, Sequence[tuple[int, int]]],
    spun_ns_by_cpu: Mapping[int, int],
    rt: bool,
    stall_us: float = STALL_US,
    iterations_by_cpu: Mapping[int, int] | None = None,
) -> dict[str, Any]:
    """The figures of one measurement: per CPU, stalls per minute at each threshold, the
    longest, the share of the time lost and the spin loop's speed (iterations per µs of the
    time not lost); over all CPUs, the stalled 1 ms periods and whether the stalls of at
    least ``stall_us`` keep to a period near 100 ms (:func:`periodicity`)."""
    per_cpu: dict[str, Any] = {}
    periods: set[int] = set()
    stall_ns = int(stall_us * 1000)
    starts = [a for gaps in gaps_by_cpu.values() for a, g in gaps if g >= stall_ns]
    for cpu, gaps in sorted(gaps_by_cpu.items()):
        spun = spun_ns_by_cpu[cpu]
        minutes = spun / 60e9 if spun else 0.0
        lengths = [g for _, g in gaps]
        per_cpu[str(cpu)] = {
            "spun_s": round(spun / 1e9, 3),
            "per_minute_ge_us": {
                f"{th:g}": round(sum(1 for g in lengths if g >= th * 1000) / minutes, 1) if minutes else None
                for th in THRESHOLDS_US
            },
            "max_us": round(max(lengths, default=0) / 1000, 1),
            "lost_fraction": round(sum(lengths) / spun, 6) if spun else None,
            "iterations_per_us": _rate(iterations_by_cpu, cpu, spun - sum(lengths)),
        }
        periods |= stalled_periods(gaps, stall_ns)
    spun_periods = min(spun_ns_by_cpu.values(), default=0) // PERIOD_NS
    return {
        "rt": rt,
        "stall_us": stall_us,
        "cpus": per_cpu,
        "stalled_periods": len(periods),
        "stalled_period_rate": round(len(periods) / spun_periods, 6) if spun_periods else None,
        "periodicity": periodicity(starts),
    }


def _spawn(
    cpus: Iterable[int] | None, seconds: float, flags: Sequence[str]
) -> dict[int, subprocess.Popen[str]]:
    chosen = sorted(cpus) if cpus is not None else sorted(os.sched_getaffinity(0))
    cmd = [sys.executable, "-m", "rabic_cli.bench.stalls"]
    return {
        cpu: subprocess.Popen(
            [*cmd, str(cpu), str(seconds), *flags],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for cpu in chosen
    }


def _collect(procs: Mapping[int, subprocess.Popen[str]], timeout_s: float) -> dict[int, dict[str, Any]]:
    """The JSON of every child (killing any still running at the end).

    Raises:
        RuntimeError: a child failed (its error output in the message).
    """
    results: dict[int, dict[str, Any]] = {}
    try:
        for cpu, p in procs.items():
            out, err = p.communicate(timeout=timeout_s)
            if p.returncode != 0:
                raise RuntimeError(f"stall process on CPU {cpu} failed ({p.returncode}): {err.strip()}")
            results[cpu] = json.loads(out)
    finally:
        _kill(procs)
    return results


def _kill(procs: Mapping[int, subprocess.Popen[str]]) -> None:
    for p in procs.values():
        if p.poll() is None:
            p.kill()
            p.wait()


def _gaps(r: Mapping[str, Any]) -> list[tuple[int, int]]:
    return [(int(a), int(b)) for a, b in r["gaps"]]


def _rate(iterations_by_cpu: Mapping[int, int] | None, cpu: int, ns: int) -> float | None:
    if iterations_by_cpu is None or cpu not in iterations_by_cpu or ns <= 0:
        return None
    return round(iterations_by_cpu[cpu] * 1000 / ns, 3)


def measure_stalls(seconds: float, cpus: Iterable[int] | None = None, *, rt: bool = True) -> dict[str, Any]:
    """Spin on every CPU of ``cpus`` (default: all this process may use) at once for
    ``seconds``, one child process each; the :func:`summarize` figures.

    Raises:
        RuntimeError: a spinner failed.
    """
    results = _collect(_spawn(cpus, seconds, ["--rt"] if rt else []), seconds * 2 + 30)
    return summarize(
        {cpu: _gaps(r) for cpu, r in results.items()},
        {cpu: int(r["spun_ns"]) for cpu, r in results.items()},
        rt=all(r["rt"] for r in results.values()),
        iterations_by_cpu={cpu: int(r["iterations"]) for cpu, r in results.items()},
    )


@dataclass(frozen=True)
class Observed:
    """What the observers saw.

    Attributes:
        late_by_cpu: the late wake-ups per CPU, ``(grid time [ns], lateness [ns])``.
        wakeups: wake-ups of the CPU that had the fewest (the periods observed).
        span_ns: the time all observers watched, first to last wake-up [ns].
        rt: every observer got its real-time priority.
    """

    late_by_cpu: dict[int, list[tuple[int, int]]]
    wakeups: int
    span_ns: tuple[int, int]
    rt: bool

    def stalls_between(self, t0_ns: int, t1_ns: int, min_ns: int = 0) -> list[tuple[int, int, int]]:
        """The observed stalls of at least ``min_ns`` that overlap ``[t0_ns, t1_ns]``
        (monotonic clock), as ``(cpu, start [ns], length [ns])``, oldest first."""
        found = [
            (cpu, t, lateness)  # the stall [t, t + lateness] (see observe)
            for cpu, gaps in self.late_by_cpu.items()
            for t, lateness in gaps
            if lateness >= min_ns and t <= t1_ns and t + lateness >= t0_ns
        ]
        return sorted(found, key=lambda s: s[1])


class Observers:
    """:func:`observe` on every CPU for ``seconds``, in child processes, while the caller runs
    its loop (see the module's docstring); :meth:`result` waits for them, :meth:`stop`
    ends them early with what they saw so far."""

    def __init__(self, seconds: float, cpus: Iterable[int] | None = None) -> None:
        self.seconds = seconds
        self._procs = _spawn(cpus, seconds, ["--rt", "--observe"])

    def stop(self) -> Observed:
        """End the observers now (SIGTERM: each stops at its next wake-up and reports);
        :meth:`result` of what they saw.

        Raises:
            RuntimeError: an observer failed.
        """
        for p in self._procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        return self.result()

    def result(self) -> Observed:
        """Wait for the observers.

        Raises:
            RuntimeError: an observer failed.
        """
        results = _collect(self._procs, self.seconds * 2 + 30)
        rs = list(results.values())
        return Observed(
            late_by_cpu={cpu: _gaps(r) for cpu, r in results.items()},
            wakeups=min((int(r["wakeups"]) for r in rs), default=0),
            span_ns=(
                max((int(r["t0_ns"]) for r in rs), default=0),
                min((int(r["t1_ns"]) for r in rs), default=-1),
            ),
            rt=all(r["rt"] for r in rs),
        )

    def close(self) -> None:
        """Kill observers still running (after an error)."""
        _kill(self._procs)


def stalls_at_trip(seen: Observed, before_ns: int, trip_ns: int) -> list[tuple[int, int, int]]:
    """The observed stalls of at least :data:`REFLEX_STALL_NS` that can explain a reflex
    tripped between the robot's health messages sent at ``before_ns`` (no reflex yet) and
    ``trip_ns`` (the reflex), as :meth:`Observed.stalls_between` lists them: none means the
    machine did not take a CPU long enough, and the loop's own software tripped it."""
    return seen.stalls_between(before_ns - TRIP_MARGIN_NS, trip_ns, REFLEX_STALL_NS)


def miss_runs(miss_ns: Sequence[int], length: int, period_ns: int = PERIOD_NS) -> list[tuple[int, int]]:
    """The runs of at least ``length`` misses in consecutive cycles (deadlines, ``miss_ns``,
    ascending, at most 1.5 periods apart), as (first, last) deadline [ns]: with ``length``
    the robot's miss limit, the reflex trips (a run ended by skipped ticks counts apart)."""
    runs: list[tuple[int, int]] = []
    start = prev = None
    n = 0
    for m in miss_ns:
        if prev is not None and m - prev <= period_ns * 3 // 2:
            n += 1
        else:
            if start is not None and prev is not None and n >= length:
                runs.append((start, prev))
            start, n = m, 1
        prev = m
    if start is not None and prev is not None and n >= length:
        runs.append((start, prev))
    return runs


def trips_in_loop(miss_ns: Sequence[int], seen: Observed, length: int = 20) -> dict[str, Any]:
    """The loop's reflex trips (runs of ``length`` misses: :func:`miss_runs`), each with the
    observed stalls of at least :data:`REFLEX_STALL_NS` over its cycles (from a period before
    its first deadline to its last): none means no CPU was taken long enough to explain it."""
    detail = []
    for first, last in miss_runs(miss_ns, length):
        found = seen.stalls_between(first - PERIOD_NS, last, REFLEX_STALL_NS)
        detail.append(
            {
                "misses_ms": round((last - first) / 1e6 + 1, 1),
                "stalls": [[cpu, round(n / 1e6, 2)] for cpu, _, n in found],
            }
        )
    return {
        "trips": len(detail),
        "trips_during_machine_stall": sum(1 for d in detail if d["stalls"]),
        "trip_detail": detail,
    }


def miss_coincidence(miss_ns: Sequence[int], seen: Observed, period_ns: int = PERIOD_NS) -> dict[str, Any]:
    """How many misses (each noticed at its deadline, ``miss_ns``) inside the observed span
    had an observed stall on some CPU in their cycle (the period before the deadline),
    against the share of all observed periods that had one: a share of misses far above
    the share of periods says the misses are the machine's doing."""
    intervals = [(t, t + lateness) for gaps in seen.late_by_cpu.values() for t, lateness in gaps]
    t0, t1 = seen.span_ns
    inside = [m for m in miss_ns if t0 + period_ns <= m <= t1]
    # a stall [a, b] overlaps the miss's cycle [m - period, m] if a <= m and b >= m - period
    matched = sum(1 for m in inside if any(a <= m and b >= m - period_ns for a, b in intervals))
    periods = len(stalled_periods(((a, b - a) for a, b in intervals), 0, period_ns))
    return {
        "rt": seen.rt,
        "late_us": LATE_NS / 1000,
        "misses_observed": len(inside),
        "misses_with_stall": matched,
        "share_of_misses": round(matched / len(inside), 3) if inside else None,
        "share_of_periods": round(periods / seen.wakeups, 5) if seen.wakeups else None,
        "late_wakeups_per_cpu": {str(c): len(g) for c, g in sorted(seen.late_by_cpu.items())},
    }


def stalls_during_loop(stats: Path, seen: Observed | None) -> dict[str, Any]:
    """``{"stalls_during_loop": …}``: the loop's misses (the emulator's ``stats`` file) against
    what the observers saw, and each reflex trip told apart; ``{}`` without observers."""
    if seen is None:
        return {}
    import numpy as np

    with np.load(stats) as z:
        miss_ns = z["miss_ns"].tolist()
    return {"stalls_during_loop": miss_coincidence(miss_ns, seen) | trips_in_loop(miss_ns, seen)}


def main(argv: list[str] | None = None) -> int:
    """One spinner: pin to CPU, optionally SCHED_FIFO, spin, print the gaps as JSON."""
    p = argparse.ArgumentParser(prog="python -m rabic_cli.bench.stalls")
    p.add_argument("cpu", type=int)
    p.add_argument("seconds", type=float)
    p.add_argument("--rt", action="store_true", help="SCHED_FIFO (where permitted)")
    p.add_argument("--observe", action="store_true", help="observe (1 kHz wake-ups) instead of spinning")
    ns = p.parse_args(argv)
    os.sched_setaffinity(0, {ns.cpu})
    rt = False
    if ns.rt:
        prio = OBSERVE_PRIORITY if ns.observe else SPIN_PRIORITY
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            rt = True
        except OSError as exc:
            print(f"stall process: SCHED_FIFO refused ({exc}): at normal priority", file=sys.stderr)
    gc.disable()  # a collection would look like a stall
    if ns.observe:
        signal.signal(signal.SIGTERM, lambda _sig, _frame: _STOP.__setitem__(0, True))
        late, wakeups, t0, t1 = observe(ns.seconds)
        report: dict[str, Any] = {"cpu": ns.cpu, "rt": rt, "wakeups": wakeups, "t0_ns": t0, "t1_ns": t1}
        report["gaps"] = late
    else:
        gaps, spun, iterations = spin(ns.seconds)
        report = {"cpu": ns.cpu, "rt": rt, "spun_ns": spun, "iterations": iterations, "gaps": gaps}
    write_report(report, sys.stdout)
    return 0


def write_report(report: dict[str, Any], out: IO[str]) -> None:
    """Write a spinner's or observer's ``report`` as JSON at normal priority: encoding at
    SCHED_FIFO above the loop holds the loop's CPU (100 k wake-ups take 73 ms on this VM, the
    reflex needs 20): soak n tripped the reflex the moment its observers were told to stop,
    0.5 s after its half hour."""
    if os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    out.write(json.dumps(report))
    out.flush()


if __name__ == "__main__":
    sys.exit(main())
