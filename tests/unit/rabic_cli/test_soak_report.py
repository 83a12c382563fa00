"""The soak's goals from its summary (rabic_cli.bench.soak_report.goals)."""

from __future__ import annotations

from typing import Any

from rabic_cli.bench.soak_report import goals, page_memory_change


def _summary(**over: Any) -> dict[str, Any]:
    s: dict[str, Any] = {
        "reflex_trips": 0,
        "reflex_trips_at_stop": 0,
        "success_rate_min": 0.97,
        "miss_rate": 0.0005,
        "rss_growth_MB": {"emulator": 0.0, "recorder": 6.7, "dashboard": 1.0, "browser": 49.3},
        "rss_floor_growth_MB": {"emulator": 0.0, "recorder": 0.3, "dashboard": 1.0, "browser": 49.3},
        "page_memory": {
            "js_heap_MB": [18.3, 38.5],
            "js_heap_peak_MB": [41.4, 42.5],
            "js_heap_growth_MB": 1.1,
            "dom_nodes": [1285, 1285],
        },
        "phi_drift": {"worst_ratio": 1.0},
        "psi_drift": {"worst_ratio": 1.05},
    }
    s.update(over)
    return s


def test_the_browser_s_rss_is_not_a_goal_its_page_s_heap_is() -> None:
    g = goals(_summary(), None, True)
    assert g["rss_floor_growth<=5.0MB"] is True  # chromium's own +49 MB is reported, not held to it
    assert g["page_heap_growth<=5.0MB"] is True  # soak o's floor rose 20 MB (one low reading), its peak 1.1
    assert g["no_reflex"] and g["dashboard_live_at_end"] and g["recording_nothing_lost"] is None
    leak = {"js_heap_MB": [20.0, 26.0], "js_heap_growth_MB": 6.0, "dom_nodes": [1285, 1900]}
    leak = goals(_summary(page_memory=leak), None, True)
    assert leak["page_heap_growth<=5.0MB"] is False
    grown = _summary(rss_floor_growth_MB={"emulator": 0.0, "recorder": 5.5, "browser": -3.0})
    assert goals(grown, None, True)["rss_floor_growth<=5.0MB"] is False
    # a soak's rows without floors (before 2026-12-25): not measured, not passed on end readings
    old = _summary(rss_floor_growth_MB={"emulator": None, "recorder": None})
    assert goals(old, None, True)["rss_floor_growth<=5.0MB"] is None
    assert goals(_summary(page_memory=None), None, None)["page_heap_growth<=5.0MB"] is None


def test_a_trip_while_stopping_fails_no_reflex() -> None:
    assert goals(_summary(reflex_trips_at_stop=1), None, True)["no_reflex"] is False
    assert goals(_summary(reflex_trips=1), None, True)["no_reflex"] is False


def test_the_page_s_heap_per_third_floor_and_peak() -> None:
    """Two bands of readings: one low reading in the first third moves the floor by 20 MB,
    not the peak (soak o's readings): the growth is the smaller rise."""
    heaps = [41.2, 18.3, 41.4, 37.7, 35.0, 37.3, 39.7, 39.2, 36.2, 40.0, 41.3, 41.9, 40.5, 25.0, 40.2]
    rows = [
        {"t_end_s": 60.0 * (i + 1), "page_memory": {"js_heap_MB": h, "dom_nodes": 1285}}
        for i, h in enumerate(heaps)
    ]
    got = page_memory_change(rows, 60.0)
    assert got is not None
    assert got["js_heap_MB"] == [18.3, 25.0]
    assert got["js_heap_peak_MB"] == [41.4, 41.9]
    assert got["js_heap_growth_MB"] == 0.5
    assert got["dom_nodes"] == [1285, 1285]
