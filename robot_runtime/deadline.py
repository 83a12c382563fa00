"""Deadline statistics of the robot side, as a real FR3 keeps them (no I/O here).

Per control cycle the robot records whether the command for the state it sent arrived in
time. A miss reuses the last torque (FCI semantics); :data:`CONSECUTIVE_MISS_LIMIT`
consecutive misses trip the communication reflex, held until an explicit recover.
``success_rate`` is libfranka's ``control_command_success_rate``: the fraction of the
last :data:`SUCCESS_RATE_WINDOW` cycles whose command arrived.
"""

from __future__ import annotations

from rabic_contract.clock import LatencyStats
from rabic_contract.codec import RejectCounter
from rabic_contract.messages import (
    CONSECUTIVE_MISS_LIMIT,
    REFLEX_COMMUNICATION,
    SUCCESS_RATE_WINDOW,
    HealthMsg,
)


class DeadlineMonitor:
    """Counters and latency windows of the robot's command deadline.

    Attributes:
        cycles: cycles closed (each a hit or a miss).
        misses: cycles without a valid command in time.
        stale: commands dropped because they answered an older state.
        rejected: rejected messages by reason.
        consecutive_misses, consecutive_misses_max: the current and longest run of misses.
        success_rate, success_rate_min: over the last 100 cycles, and its minimum.
        success_rate_min_recent, consecutive_misses_max_recent: the minimum success rate
            and the longest miss run since the previous :meth:`health` (its interval).
        rtt: state sent → matching command received [µs].
        jitter: state publication lateness against the absolute tick grid [µs].
        reflex_reason: why the reflex is active (``""``: none).
        reflex_tick: tick at which it tripped (-1: never).
    """

    def __init__(
        self,
        miss_limit: int = CONSECUTIVE_MISS_LIMIT,
        window: int = SUCCESS_RATE_WINDOW,
        latency_window: int = 2000,
    ) -> None:
        """Create the counters.

        Args:
            miss_limit: consecutive misses that trip the reflex.
            window: cycles of the success-rate window.
            latency_window: samples kept for the health percentiles (2000 = the last 2 s;
                small enough that computing them at 10 Hz costs the loop little).
        """
        self.miss_limit = miss_limit
        self._window = bytearray(window)  # 1 = command received
        self._wsize = window
        self.rtt = LatencyStats(latency_window)
        self.jitter = LatencyStats(latency_window)
        self.rtt_log: LatencyStats | None = None
        self.jitter_log: LatencyStats | None = None
        self.miss_log: list[int] | None = None
        self.rejected = RejectCounter()
        self.reset()

    def reset(self) -> None:
        """Start over (new run)."""
        self.cycles = 0
        self.misses = 0
        self.stale = 0
        self.consecutive_misses = 0
        self.consecutive_misses_max = 0
        self._window[:] = b"\x01" * self._wsize
        self._ok_in_window = self._wsize
        self._pos = 0
        self.success_rate = 1.0
        self.success_rate_min = 1.0
        self.success_rate_min_recent = 1.0
        self.consecutive_misses_max_recent = 0
        self.reflex_reason = ""
        self.reflex_tick = -1
        self.reflex_trips = 0
        self.rtt.clear()
        self.jitter.clear()
        self.rejected.clear()

    def _push(self, ok: int) -> None:
        old = self._window[self._pos]
        self._window[self._pos] = ok
        self._pos = (self._pos + 1) % self._wsize
        self._ok_in_window += ok - old
        self.success_rate = self._ok_in_window / self._wsize
        if self.success_rate < self.success_rate_min_recent:
            self.success_rate_min_recent = self.success_rate
            if self.success_rate < self.success_rate_min:
                self.success_rate_min = self.success_rate

    def hit(self, rtt_ns: int) -> None:
        """The command for the current state arrived in time."""
        self.cycles += 1
        self.consecutive_misses = 0
        self.rtt.add_ns(rtt_ns)
        if self.rtt_log is not None:
            self.rtt_log.add_ns(rtt_ns)
        self._push(1)

    def miss(self, tick: int, t_ns: int = 0) -> bool:
        """No command in time (noticed at ``t_ns``, the caller's monotonic clock [ns]: kept
        with :meth:`keep_all_samples`). Returns True when this miss trips the reflex."""
        self.cycles += 1
        self.misses += 1
        if self.miss_log is not None:
            self.miss_log.append(t_ns)
        self.consecutive_misses += 1
        if self.consecutive_misses > self.consecutive_misses_max_recent:
            self.consecutive_misses_max_recent = self.consecutive_misses
            if self.consecutive_misses > self.consecutive_misses_max:
                self.consecutive_misses_max = self.consecutive_misses
        self._push(0)
        if self.consecutive_misses >= self.miss_limit and not self.reflex_reason:
            self.trip(REFLEX_COMMUNICATION, tick)
            return True
        return False

    def keep_all_samples(self, capacity: int) -> None:
        """Also keep up to ``capacity`` samples of the whole run, and the time of every miss
        (for benchmarks)."""
        self.rtt_log = LatencyStats(capacity)
        self.jitter_log = LatencyStats(capacity)
        self.miss_log = []

    def add_jitter(self, lateness_ns: int) -> None:
        """Record a tick's lateness against its absolute deadline."""
        self.jitter.add_ns(lateness_ns)
        if self.jitter_log is not None:
            self.jitter_log.add_ns(lateness_ns)

    def trip(self, reason: str, tick: int) -> None:
        """Enter the reflex (safe stop) for ``reason``."""
        self.reflex_reason = reason
        self.reflex_tick = tick
        self.reflex_trips += 1

    def recover(self) -> None:
        """Leave the reflex (explicit recover); the miss run starts over."""
        self.reflex_reason = ""
        self.consecutive_misses = 0

    @property
    def reflex(self) -> bool:
        """Whether a reflex is active."""
        return bool(self.reflex_reason)

    def health(
        self, robot_id: str, seq: int, t_send_ns: int, tick: int, mode: str, lease_holder: str
    ) -> HealthMsg:
        """A health message with the current figures (percentiles computed now); starts the
        next interval of the ``_recent`` figures (at the current success rate and miss run).

        Call it from the thread that closes the cycles (the robot's loop), or after it ended.
        """
        msg = HealthMsg(
            robot_id=robot_id,
            seq=seq,
            t_send_ns=t_send_ns,
            tick=tick,
            cycles=self.cycles,
            misses=self.misses,
            stale=self.stale,
            rejected=self.rejected.snapshot(),
            consecutive_misses=self.consecutive_misses,
            consecutive_misses_max=self.consecutive_misses_max,
            success_rate=self.success_rate,
            success_rate_min=self.success_rate_min,
            success_rate_min_recent=self.success_rate_min_recent,
            consecutive_misses_max_recent=self.consecutive_misses_max_recent,
            rtt_us=self.rtt.summary(),
            jitter_us=self.jitter.summary(),
            reflex=self.reflex,
            reflex_reason=self.reflex_reason,
            mode=mode,
            lease_holder=lease_holder,
        )
        self.success_rate_min_recent = self.success_rate
        self.consecutive_misses_max_recent = self.consecutive_misses
        return msg
