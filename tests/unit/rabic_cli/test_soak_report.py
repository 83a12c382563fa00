"""The soak's goals from its summary (rabic_cli.bench.soak_report.goals)."""

from __future__ import annotations

from typing import Any

from rabic_cli.bench.soak_report import goals


def _summary(**over: Any) -> dict[str, Any]:
    s: dict[str, Any] = {
        "reflex_trips": 0,
        "reflex_trips_at_stop": 0,
        "success_rate_min": 0.97,
        "miss_rate": 0.0005,
        "rss_growth_MB": {"emulator": 0.0, "recorder": 3.4, "dashboard": 1.0, "browser": 49.3},
        "page_memory": {"js_heap_MB": [25.2, 22.8], "dom_nodes": [1285, 1285]},
        "phi_drift": {"worst_ratio": 1.0},
        "psi_drift": {"worst_ratio": 1.05},
    }
    s.update(over)
    return s


def test_the_browser_s_rss_is_not_a_goal_its_page_s_heap_is() -> None:
    g = goals(_summary(), None, True)
    assert g["rss_growth<=5.0MB"] is True  # chromium's own +49 MB is reported, not held to it
    assert g["page_heap_growth<=5.0MB"] is True
    assert g["no_reflex"] and g["dashboard_live_at_end"] and g["recording_nothing_lost"] is None
    leak = goals(_summary(page_memory={"js_heap_MB": [20.0, 26.0], "dom_nodes": [1285, 1900]}), None, True)
    assert leak["page_heap_growth<=5.0MB"] is False
    grown = _summary(rss_growth_MB={"emulator": 0.0, "recorder": 5.5, "browser": -3.0})
    assert goals(grown, None, True)["rss_growth<=5.0MB"] is False
    assert goals(_summary(page_memory=None), None, None)["page_heap_growth<=5.0MB"] is None


def test_a_trip_while_stopping_fails_no_reflex() -> None:
    assert goals(_summary(reflex_trips_at_stop=1), None, True)["no_reflex"] is False
    assert goals(_summary(reflex_trips=1), None, True)["no_reflex"] is False
