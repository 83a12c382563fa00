"""What `rabic bench soak` watches while the loop runs, gathered into one row per interval:
the robot's health counters (:class:`HealthTally`), the controller's estimates
(:class:`EstimatePeaks`), the CPU and memory of every process (:class:`ProcessSampler`)
and what the recorder wrote so far (:class:`RecordingTail`).

The first two are fed by Zenoh callbacks (any thread) and read by the soak's main thread
at each row boundary (``take_row``), under one lock each.
"""

from __future__ import annotations

import contextlib
import io
import statistics
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from mcap.exceptions import EndOfFile
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from rabic_cli.bench.results import cpu_s
from rabic_contract.codec import decode_health, decode_telemetry
from rabic_contract.errors import DecodeError
from rabic_contract.messages import HealthMsg
from rabic_recorder.recorder import RAW_ENCODING, STREAMS

MB = 1024.0 * 1024.0


@dataclass
class _HealthRow:
    messages: int = 0
    consecutive_misses_max: int = 0
    success_rate_min: float = 1.0
    reflex_trips: int = 0
    rtt_p50_us: list[float] = field(default_factory=list)
    rtt_p99_us: float = 0.0
    rtt_max_us: float = 0.0


class HealthTally:
    """The robot's ``health`` messages (10 Hz) summed over a soak.

    The robot's counters run since its start or its last ``restart_scenario`` (the WMM
    soak restarts every period): a drop of ``cycles`` marks a restart, and the counts
    before it are carried over. What ran between the last health message before a restart
    and the restart itself (< 0.1 s per restart) is not counted.

    Per row: cycles and misses exactly (differences of the carried-over counters); the
    longest miss run and the lowest success rate exactly from the robot's figures since its
    previous message (``*_recent``; every robot of this project sends them), else only as
    far as the 10 Hz samples show them (a new maximum or minimum of the robot's running
    figures, and the current values: a dip between two samples that sets no new minimum
    would be missed);
    reflex trips as rising edges of ``reflex`` (a reflex lasts until recover or restart),
    each also kept in :attr:`trips` with the send times of the messages around it;
    round trip: the median of the robot's 2-s window p50s, the largest window p99 (an
    upper bound of the row's p99: no window has more than 1 % above it) and the largest
    window maximum (exact: the windows overlap, every sample is in one).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._prev: HealthMsg | None = None
        self._base_cycles = 0
        self._base_misses = 0
        self._row = _HealthRow()
        self._row_start = (0, 0)
        self.restarts = 0
        self.rejected = 0
        self.trips: list[tuple[int, int, int]] = []
        """Every reflex trip: the robot's send time [ns] of the last health message before it
        (its first message's minus 0.1 s when none), of the first with it, and that one's tick."""

    @property
    def last(self) -> HealthMsg | None:
        """The newest health message."""
        with self._lock:
            return self._prev

    def totals(self) -> tuple[int, int]:
        """(cycles, misses) since the soak's robot started."""
        with self._lock:
            return self._totals()

    def _totals(self) -> tuple[int, int]:
        p = self._prev
        if p is None:
            return self._base_cycles, self._base_misses
        return self._base_cycles + p.cycles, self._base_misses + p.misses

    def on_payload(self, payload: bytes) -> None:
        """A ``health`` payload (a Zenoh callback)."""
        try:
            h = decode_health(payload)
        except DecodeError:
            with self._lock:
                self.rejected += 1
            return
        with self._lock:
            self._add(h)

    def _add(self, h: HealthMsg) -> None:
        prev = self._prev
        if prev is not None and h.cycles < prev.cycles:  # restart_scenario zeroed them
            self._base_cycles += prev.cycles
            self._base_misses += prev.misses
            self.restarts += 1
            prev = None
        r = self._row
        r.messages += 1
        if h.consecutive_misses_max > (prev.consecutive_misses_max if prev else 0):
            r.consecutive_misses_max = max(r.consecutive_misses_max, h.consecutive_misses_max)
        r.consecutive_misses_max = max(r.consecutive_misses_max, h.miss_run_recent)
        if h.success_rate_min < (prev.success_rate_min if prev else 1.0):
            r.success_rate_min = min(r.success_rate_min, h.success_rate_min)
        r.success_rate_min = min(r.success_rate_min, h.success_rate_low)
        if h.reflex and not (prev is not None and prev.reflex):
            r.reflex_trips += 1
            before = prev.t_send_ns if prev is not None else h.t_send_ns - 100_000_000
            self.trips.append((before, h.t_send_ns, h.tick))
        if h.rtt_us.count:
            r.rtt_p50_us.append(h.rtt_us.p50_us)
            r.rtt_p99_us = max(r.rtt_p99_us, h.rtt_us.p99_us)
            r.rtt_max_us = max(r.rtt_max_us, h.rtt_us.max_us)
        self._prev = h

    def take_row(self) -> dict[str, Any]:
        """The figures since the previous call; starts the next row."""
        with self._lock:
            r, self._row = self._row, _HealthRow()
            cycles, misses = self._totals()
            c0, m0 = self._row_start
            self._row_start = (cycles, misses)
            last = self._prev
        d_cycles, d_misses = cycles - c0, misses - m0
        return {
            "cycles": d_cycles,
            "misses": d_misses,
            "miss_rate": round(d_misses / d_cycles, 6) if d_cycles else None,
            "consecutive_misses_max": r.consecutive_misses_max,
            "success_rate_min": round(r.success_rate_min, 3),
            "reflex_trips": r.reflex_trips,
            "reflex_now": bool(last.reflex) if last is not None else None,
            "rtt_us": {
                "p50": round(statistics.median(r.rtt_p50_us), 1) if r.rtt_p50_us else None,
                "p99": round(r.rtt_p99_us, 1),
                "max": round(r.rtt_max_us, 1),
            },
            "health_messages": r.messages,
        }


class EstimatePeaks:
    """Per joint, the largest |φ̂| (over the Taylor terms) and ψ̂ in the controller's
    ``telemetry`` (50 Hz) since the last row."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._phi: np.ndarray | None = None
        self._psi: np.ndarray | None = None
        self._messages = 0
        self.rejected = 0

    def on_payload(self, payload: bytes) -> None:
        """A ``telemetry`` payload (a Zenoh callback)."""
        try:
            t = decode_telemetry(payload)
        except DecodeError:
            with self._lock:
                self.rejected += 1
            return
        phi = None if t.phi_hat is None else np.abs(t.phi_hat).max(axis=1)
        psi = None if t.psi_hat is None else np.asarray(t.psi_hat, dtype=float)
        with self._lock:
            self._messages += 1
            if phi is not None:
                self._phi = phi.copy() if self._phi is None else np.maximum(self._phi, phi)
            if psi is not None:
                self._psi = psi.copy() if self._psi is None else np.maximum(self._psi, psi)

    def take_row(self) -> dict[str, Any]:
        """``phi_abs_max`` and ``psi_max`` per joint (None for a PD controller), and the
        number of telemetry messages, since the previous call."""
        with self._lock:
            phi, psi, n = self._phi, self._psi, self._messages
            self._phi = self._psi = None
            self._messages = 0
        return {
            "phi_abs_max": None if phi is None else [round(float(x), 5) for x in phi],
            "psi_max": None if psi is None else [round(float(x), 5) for x in psi],
            "telemetry_messages": n,
        }


MEMORY_SAMPLE_S = 0.37
"""How often :meth:`ProcessSampler.sample_memory` is called between rows [s]: not a divisor
of the recorder's 1 s chunk, so the samples walk over every phase of its cycle."""


class ProcessSampler:
    """CPU [% of one core] and resident memory [MB] of each watched process between rows;
    a ``tree`` process counts with all its descendants (the browser: Playwright's driver and
    chromium's processes; their RSS summed, so shared pages count more than once).

    Memory is read at each row's end (``rss_MB``) and, for the processes that are not trees,
    also every :data:`MEMORY_SAMPLE_S` in between: each row has the lowest and highest
    reading (``rss_floor_MB``, ``rss_peak_MB``; a tree's are its end reading). One reading a
    row cannot tell a leak from a process's own cycle: the recorder's RSS climbs ~2.4 MB
    through every 1 s chunk it builds and drops when the chunk is written (sampled every 50
    ms, `rabic up --record`, 2026-12-25), more while its queue holds a backlog, and a 60 s
    row falls on the same point of that cycle for minutes, then on another (soak r: 61.7 MB
    for 20 rows, then 65–69). The floor is what the process keeps.
    """

    def __init__(self) -> None:
        self._procs: dict[str, tuple[psutil.Process, bool]] = {}
        self._cpu: dict[str, float] = {}
        self._t_ns = 0
        self._floor: dict[str, float] = {}
        self._peak: dict[str, float] = {}
        self._kernel: dict[str, psutil.Process] = {}

    def watch(self, name: str, pid: int, *, tree: bool = True) -> None:
        """Add a process (its CPU counts from now)."""
        p = psutil.Process(pid)
        self._procs[name] = (p, tree)
        self._cpu[name] = self._cpu_s(p, tree)

    def watch_kernel_thread(self, name: str, pid: int) -> None:
        """Add a kernel thread: its CPU only, in ``kernel_cpu_percent`` (e.g. ``kdamond``,
        which the loops' real-time scope pauses: :mod:`rabic_contract.reclaim`)."""
        p = psutil.Process(pid)
        self._kernel[name] = p
        self._cpu[name] = self._cpu_s(p, False)

    @staticmethod
    def _members(p: psutil.Process, tree: bool) -> list[psutil.Process]:
        if not tree:
            return [p]
        try:
            return [p, *p.children(recursive=True)]
        except psutil.Error:
            return []

    def _cpu_s(self, p: psutil.Process, tree: bool) -> float:
        total = 0.0
        for m in self._members(p, tree):
            with contextlib.suppress(psutil.Error):
                total += cpu_s(m)
        return total

    def _rss_MB(self, p: psutil.Process, tree: bool) -> float:
        total = 0
        for m in self._members(p, tree):
            with contextlib.suppress(psutil.Error):
                total += m.memory_info().rss
        return total / MB

    def start(self, now_ns: int) -> None:
        """Start the first row at ``now_ns`` (monotonic)."""
        self._t_ns = now_ns
        self._cpu = {name: self._cpu_s(p, tree) for name, (p, tree) in self._procs.items()}
        self._cpu.update({name: self._cpu_s(p, False) for name, p in self._kernel.items()})
        self._floor.clear()
        self._peak.clear()

    def _note(self, name: str, mb: float) -> None:
        self._floor[name] = min(mb, self._floor.get(name, mb))
        self._peak[name] = max(mb, self._peak.get(name, mb))

    def sample_memory(self) -> None:
        """Read the RSS of every watched process that is not a tree into the row's floor and
        peak (~45 µs a process: under 0.1 % of a core for six every 0.37 s)."""
        for name, (p, tree) in self._procs.items():
            if not tree:
                with contextlib.suppress(psutil.Error):
                    self._note(name, p.memory_info().rss / MB)

    def take_row(self, now_ns: int) -> dict[str, Any]:
        """``cpu_percent``, ``rss_MB`` (now), ``rss_floor_MB`` and ``rss_peak_MB`` (over the
        row's readings, now's included) by process since the previous call (None: gone), and
        ``kernel_cpu_percent`` by kernel thread if any is watched."""
        wall_s = max((now_ns - self._t_ns) * 1e-9, 1e-9)
        cpu: dict[str, float | None] = {}
        rss: dict[str, float | None] = {}
        floor: dict[str, float | None] = {}
        peak: dict[str, float | None] = {}
        for name, (p, tree) in self._procs.items():
            if not p.is_running():
                cpu[name] = rss[name] = floor[name] = peak[name] = None
                continue
            c = self._cpu_s(p, tree)
            cpu[name] = round(100.0 * (c - self._cpu[name]) / wall_s, 1)
            mb = self._rss_MB(p, tree)
            self._note(name, mb)
            rss[name] = round(mb, 1)
            floor[name], peak[name] = round(self._floor[name], 1), round(self._peak[name], 1)
            self._cpu[name] = c
        kernel: dict[str, float | None] = {}
        for name, p in self._kernel.items():
            if not p.is_running():
                kernel[name] = None
                continue
            c = self._cpu_s(p, False)
            kernel[name] = round(100.0 * (c - self._cpu[name]) / wall_s, 2)
            self._cpu[name] = c
        self._t_ns = now_ns
        self._floor.clear()
        self._peak.clear()
        out: dict[str, Any] = {"cpu_percent": cpu, "rss_MB": rss, "rss_floor_MB": floor, "rss_peak_MB": peak}
        if self._kernel:
            out["kernel_cpu_percent"] = kernel
        return out


@dataclass
class SeqCount:
    """Messages of one kind and their senders' ``seq`` (one sender per kind in a soak):
    ``published`` is how many the sender numbered from the first recorded to the last
    (``seq`` goes up by one per message), summed over runs if a sender restarted."""

    count: int = 0
    first: int = -1
    last: int = -1
    spans: int = 0
    restarts: int = 0

    def add(self, seq: int) -> None:
        """One recorded message with ``seq``."""
        self.count += 1
        if self.first < 0:
            self.first = self.last = seq
            return
        if seq < self.last:  # the sender restarted: a new run of seq
            self.spans += self.last - self.first + 1
            self.first = seq
            self.restarts += 1
        self.last = seq

    @property
    def published(self) -> int:
        """Messages the sender published over the recorded span."""
        return self.spans + (self.last - self.first + 1 if self.first >= 0 else 0)

    @property
    def lost(self) -> int:
        """Published over the recorded span but not recorded."""
        return max(0, self.published - self.count)

    def as_dict(self) -> dict[str, int]:
        """``recorded``, ``published`` and ``lost``."""
        return {"recorded": self.count, "published": self.published, "lost": self.lost}


_MAGIC_SIZE = 8
_RECORD_HEADER = struct.Struct("<BQ")  # opcode, content length


class RecordingTail:
    """Follows an MCAP file while the recorder writes it: each :meth:`poll` reads the
    top-level records completed since the last one (the recorder closes a chunk at least
    every second) and counts the raw messages per kind (:class:`SeqCount`)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._offset = 0
        self._raw_kind: dict[int, str] = {}
        self.kinds: dict[str, SeqCount] = {k: SeqCount() for k in STREAMS}
        self.bytes_read = 0

    def poll(self) -> None:
        """Count what was completed since the last call."""
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self._offset)
                data = fh.read()
        except FileNotFoundError:
            return
        pos = _MAGIC_SIZE if self._offset == 0 else 0
        if len(data) < pos:
            return
        start = pos
        while pos + _RECORD_HEADER.size <= len(data):
            _, length = _RECORD_HEADER.unpack_from(data, pos)
            end = pos + _RECORD_HEADER.size + length
            if end > len(data):
                break
            pos = end
        if pos == start:
            return
        reader = StreamReader(io.BytesIO(data[start:pos]), skip_magic=True)
        with contextlib.suppress(EndOfFile):
            for rec in reader.records:
                if isinstance(rec, Channel):
                    if rec.message_encoding == RAW_ENCODING:
                        self._raw_kind[rec.id] = rec.metadata.get("key", rec.topic).rsplit("/", 1)[-1]
                elif isinstance(rec, Message):
                    kind = self._raw_kind.get(rec.channel_id)
                    if kind in self.kinds:
                        self.kinds[kind].add(rec.sequence)
        self._offset += pos
        self.bytes_read = self._offset

    def counts(self) -> dict[str, dict[str, int]]:
        """Per kind: recorded, published (over the recorded span) and lost so far."""
        return {k: c.as_dict() for k, c in self.kinds.items()}
