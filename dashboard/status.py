"""What the page says about the links and the deadline health (pure: no I/O, no viser).

Staleness: a stream is *live* while its last message is younger than ``stale_after_s``,
*stale* after that, *absent* if nothing has arrived yet. The robot is judged by its
``state`` (polled at 50 Hz) and ``health`` (10 Hz) and its liveliness token (``gone``
as soon as the token is withdrawn); the controller by its ``telemetry`` (50 Hz).

Health levels: every figure gets ``ok``, ``warn`` or ``bad`` by the thresholds of
:class:`HealthThresholds`, derived from the robot's deadline rules (docs/protocol.md §5).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from rabic_contract.errors import ParameterError
from rabic_contract.messages import CONSECUTIVE_MISS_LIMIT, HealthMsg
from rabic_contract.robot import MODE_ESTOP, MODE_IDLE, MODE_MOVE, MODE_REFLEX

LIVE = "live"
STALE = "stale"
ABSENT = "absent"
GONE = "gone"

OK = "ok"
WARN = "warn"
BAD = "bad"
LEVELS = (OK, WARN, BAD)


def _age_s(now_ns: int, last_ns: int) -> float | None:
    return None if last_ns <= 0 else max(0.0, (now_ns - last_ns) * 1e-9)


@dataclass(frozen=True, slots=True)
class LinkState:
    """Whether the robot and the controller are heard from.

    Attributes:
        robot: ``live``, ``stale``, ``absent`` or ``gone`` (liveliness token withdrawn).
        controller: ``live``, ``stale`` or ``absent``.
        robot_age_s: time since the robot's last state or health [s] (None: never).
        controller_age_s: time since the controller's last telemetry [s] (None: never).
    """

    robot: str
    controller: str
    robot_age_s: float | None
    controller_age_s: float | None

    @property
    def all_live(self) -> bool:
        """Both streams are live."""
        return self.robot == LIVE and self.controller == LIVE


def link_state(
    now_ns: int,
    last_state_ns: int,
    last_health_ns: int,
    last_telemetry_ns: int,
    alive: bool | None,
    stale_after_s: float,
) -> LinkState:
    """Judge the links from the last receive times (``time.monotonic_ns()``, 0 = never).

    Args:
        now_ns: the current monotonic time [ns].
        last_state_ns, last_health_ns, last_telemetry_ns: last receive times [ns].
        alive: the robot's liveliness token is present (True), was withdrawn (False),
            or is unknown (None, e.g. a robot reached without liveliness).
        stale_after_s: silence that makes a stream stale [s].
    """
    robot_last = max(last_state_ns, last_health_ns)
    robot_age = _age_s(now_ns, robot_last)
    if alive is False and (robot_age is None or robot_age > 0.1):
        robot = GONE
    elif robot_age is None:
        robot = ABSENT
    else:
        robot = LIVE if robot_age <= stale_after_s else STALE
    ctl_age = _age_s(now_ns, last_telemetry_ns)
    controller = ABSENT if ctl_age is None else LIVE if ctl_age <= stale_after_s else STALE
    return LinkState(robot, controller, robot_age, ctl_age)


class MissRateWindow:
    """Miss rate over the last ``window_s`` of health messages (Δmisses / Δcycles).

    The counters restart with ``restart_scenario``: a decrease of ``cycles`` starts over.
    """

    def __init__(self, window_s: float = 2.0) -> None:
        if not (math.isfinite(window_s) and window_s > 0):
            raise ParameterError("window_s", f"got {window_s!r}", "a time > 0 [s]")
        self.window_ns = int(window_s * 1e9)
        self._samples: deque[tuple[int, int, int]] = deque()

    def add(self, t_ns: int, cycles: int, misses: int) -> None:
        """Record one health message's counters at receive time ``t_ns``."""
        s = self._samples
        if s and cycles < s[-1][1]:
            s.clear()
        s.append((t_ns, cycles, misses))
        while len(s) > 2 and t_ns - s[1][0] >= self.window_ns:
            s.popleft()

    def rate(self) -> float | None:
        """Misses per cycle over the window (None until two messages span some cycles)."""
        s = self._samples
        if len(s) < 2:
            return None
        d_cycles = s[-1][1] - s[0][1]
        if d_cycles <= 0:
            return None
        return (s[-1][2] - s[0][2]) / d_cycles


@dataclass(frozen=True, slots=True)
class HealthThresholds:
    """Where a health figure turns ``warn`` and ``bad``.

    Attributes:
        miss_rate_warn, miss_rate_bad: misses per cycle (0.1 % and 1 %: at 1 % a 1 kHz
            loop drops a command every 0.1 s on average).
        success_warn, success_bad: ``success_rate`` (fraction of the last 100 cycles in
            time) below these.
        consecutive_warn, consecutive_bad: a current run of misses this long (the reflex
            trips at :data:`CONSECUTIVE_MISS_LIMIT` = 20).
        rtt_warn_fraction, rtt_bad_fraction: round-trip p99 as a fraction of the control
            period (the deadline is one period minus the robot's guard, ~0.9 period).
    """

    miss_rate_warn: float = 1e-3
    miss_rate_bad: float = 1e-2
    success_warn: float = 0.99
    success_bad: float = 0.9
    consecutive_warn: int = 3
    consecutive_bad: int = CONSECUTIVE_MISS_LIMIT // 2
    rtt_warn_fraction: float = 0.5
    rtt_bad_fraction: float = 0.9

    def __post_init__(self) -> None:
        if not 0 <= self.miss_rate_warn <= self.miss_rate_bad <= 1:
            raise ParameterError("miss_rate", "warn/bad out of order", "0 <= warn <= bad <= 1")
        if not 0 <= self.success_bad <= self.success_warn <= 1:
            raise ParameterError("success", "warn/bad out of order", "0 <= bad <= warn <= 1")
        if not 0 < self.consecutive_warn <= self.consecutive_bad:
            raise ParameterError("consecutive", "warn/bad out of order", "0 < warn <= bad")
        if not 0 < self.rtt_warn_fraction <= self.rtt_bad_fraction:
            raise ParameterError("rtt_fraction", "warn/bad out of order", "0 < warn <= bad")


@dataclass(frozen=True, slots=True)
class Figure:
    """One line of the health panel.

    Attributes:
        key: stable id (used as an HTML data attribute).
        label: what it is.
        text: its value, formatted.
        level: ``ok``, ``warn`` or ``bad``.
    """

    key: str
    label: str
    text: str
    level: str


def _above(x: float, warn: float, bad: float) -> str:
    return BAD if x >= bad else WARN if x >= warn else OK


def _below(x: float, warn: float, bad: float) -> str:
    return BAD if x < bad else WARN if x < warn else OK


def _pct(x: float) -> str:
    return f"{100 * x:.2f} %" if x < 0.1 else f"{100 * x:.1f} %"


def assess_health(
    h: HealthMsg,
    recent_miss_rate: float | None,
    period_ns: int,
    th: HealthThresholds | None = None,
) -> list[Figure]:
    """The health panel's figures with their levels.

    Args:
        h: the latest health message.
        recent_miss_rate: misses per cycle over the last seconds (None: unknown).
        period_ns: the robot's control period [ns].
        th: thresholds (default :class:`HealthThresholds()`).
    """
    th = th or HealthThresholds()
    period_us = period_ns * 1e-3
    total = h.misses / h.cycles if h.cycles else 0.0
    mode_level = {MODE_MOVE: OK, MODE_IDLE: WARN, MODE_REFLEX: BAD, MODE_ESTOP: BAD}.get(h.mode, WARN)
    if h.reflex:
        reflex_text, reflex_level = h.reflex_reason or "active", BAD
    else:
        reflex_text, reflex_level = "none", OK
    figures = [
        Figure("mode", "mode", h.mode.upper() if h.mode in (MODE_REFLEX, MODE_ESTOP) else h.mode, mode_level),
        Figure("reflex", "reflex", reflex_text, reflex_level),
    ]
    if recent_miss_rate is None:
        figures.append(Figure("miss_rate_recent", "miss rate (last 2 s)", "– (no control cycles)", OK))
    else:
        figures.append(
            Figure(
                "miss_rate_recent",
                "miss rate (last 2 s)",
                _pct(recent_miss_rate),
                _above(recent_miss_rate, th.miss_rate_warn, th.miss_rate_bad),
            )
        )
    rtt = h.rtt_us
    rtt_level = (
        _above(rtt.p99_us, th.rtt_warn_fraction * period_us, th.rtt_bad_fraction * period_us)
        if rtt.count
        else OK
    )
    figures += [
        Figure(
            "miss_rate",
            "miss rate (total)",
            f"{_pct(total)} ({h.misses} of {h.cycles})",
            _above(total, th.miss_rate_warn, th.miss_rate_bad),
        ),
        Figure(
            "success_rate",
            f"success rate ({'now' if h.success_rate_min_recent is None else 'last 0.1 s'} / min)",
            f"{h.success_rate_low:.2f} / {h.success_rate_min:.2f}",
            _below(h.success_rate_low, th.success_warn, th.success_bad),
        ),
        Figure(
            "consecutive_misses",
            "consecutive misses (now / max)",
            f"{h.consecutive_misses} / {h.consecutive_misses_max}",
            _above(h.consecutive_misses, th.consecutive_warn, th.consecutive_bad),
        ),
        Figure(
            "rtt",
            "round trip p50 / p90 / p99 / p99.9 / max",
            (
                f"{rtt.p50_us:.0f} / {rtt.p90_us:.0f} / {rtt.p99_us:.0f} / {rtt.p999_us:.0f} / "
                f"{rtt.max_us:.0f} µs"
                if rtt.count
                else "no samples"
            ),
            rtt_level,
        ),
        Figure(
            "jitter",
            "tick jitter p99 / max",
            f"{h.jitter_us.p99_us:.0f} / {h.jitter_us.max_us:.0f} µs",
            _above(h.jitter_us.p99_us, th.rtt_warn_fraction * period_us, period_us),
        ),
        Figure(
            "stale_rejected",
            "stale / rejected commands",
            f"{h.stale} / {h.rejected_total}"
            + (
                " (" + ", ".join(f"{k} {v}" for k, v in sorted(h.rejected.items())) + ")"
                if h.rejected
                else ""
            ),
            WARN if h.rejected_total else OK,
        ),
        Figure("lease", "lease holder", h.lease_holder or "free", OK if h.lease_holder else WARN),
    ]
    return figures


def worst(levels: list[str]) -> str:
    """The worst of some levels (``ok`` if none)."""
    return BAD if BAD in levels else WARN if WARN in levels else OK
