"""The robot's deadline figures: the running ones and those since the previous health message."""

from __future__ import annotations

from robot_runtime.deadline import DeadlineMonitor


def _run(mon: DeadlineMonitor, pattern: str) -> None:
    """Close one cycle per character: ``.`` a hit, ``x`` a miss."""
    for tick, c in enumerate(pattern):
        if c == "x":
            mon.miss(tick)
        else:
            mon.hit(300_000)


def _health(mon: DeadlineMonitor) -> tuple[float | None, int | None, float, int]:
    h = mon.health("fr3", 1, 0, 0, "move", "")
    return (
        h.success_rate_min_recent,
        h.consecutive_misses_max_recent,
        h.success_rate_min,
        h.consecutive_misses_max,
    )


def test_recent_figures_cover_the_cycles_since_the_previous_health_message() -> None:
    mon = DeadlineMonitor(miss_limit=10, window=10)
    _run(mon, "..xxx.....")  # 3 misses in a 10-cycle window: 0.7, a run of 3
    assert _health(mon) == (0.7, 3, 0.7, 3)
    _run(mon, "..x.......")  # the window drops the old misses: 0.7 until the 4th cycle, 0.9 at the end
    assert _health(mon) == (0.7, 1, 0.7, 3)
    _run(mon, "." * 20)
    assert _health(mon) == (0.9, 0, 0.7, 3)  # the interval starts at the rate of its start


def test_a_dip_that_sets_no_new_minimum_is_seen_in_its_interval() -> None:
    mon = DeadlineMonitor(miss_limit=10, window=10)
    _run(mon, "xxxx" + "." * 20)
    assert _health(mon)[0] == 0.6
    _run(mon, "." * 20)
    assert _health(mon)[0] == 1.0
    _run(mon, "xx" + "." * 20)  # 0.8: above the running minimum, invisible to it
    assert _health(mon) == (0.8, 2, 0.6, 4)


def test_a_run_still_going_at_a_health_message_counts_whole_in_the_next() -> None:
    mon = DeadlineMonitor(miss_limit=10, window=100)
    _run(mon, "..xx")
    assert _health(mon)[1] == 2
    _run(mon, "xxx.")
    assert _health(mon)[1] == 5
    mon.reset()
    assert _health(mon)[:2] == (1.0, 0)
