"""Staleness and health levels (pure logic), and the HTML the page shows for them."""

from __future__ import annotations

import numpy as np
import pytest

from dashboard.html import health_html, joint_labels, status_html, torque_bars_html
from dashboard.status import (
    ABSENT,
    BAD,
    GONE,
    LIVE,
    OK,
    STALE,
    WARN,
    HealthThresholds,
    MissRateWindow,
    assess_health,
    link_state,
    worst,
)
from rabic_contract.clock import LatencySummary
from rabic_contract.errors import ParameterError
from rabic_contract.messages import HealthMsg

S = 1_000_000_000


def _health(**kw: object) -> HealthMsg:
    base: dict[str, object] = dict(
        robot_id="fr3",
        seq=1,
        t_send_ns=0,
        tick=1000,
        cycles=1000,
        misses=0,
        stale=0,
        rejected={},
        consecutive_misses=0,
        consecutive_misses_max=0,
        success_rate=1.0,
        success_rate_min=1.0,
        rtt_us=LatencySummary(100, 200.0, 250.0, 300.0, 350.0, 400.0),
        jitter_us=LatencySummary(100, 10.0, 20.0, 30.0, 40.0, 50.0),
        reflex=False,
        reflex_reason="",
        mode="move",
        lease_holder="rabic@fr3",
    )
    base.update(kw)
    return HealthMsg(**base)  # type: ignore[arg-type]


def test_link_is_live_then_stale_after_the_threshold() -> None:
    now = 100 * S
    live = link_state(now, now - S // 10, now - S // 5, now - S // 10, True, 0.5)
    assert (live.robot, live.controller) == (LIVE, LIVE) and live.all_live
    ctl_dead = link_state(now, now - S // 10, now - S // 5, now - 2 * S, True, 0.5)
    assert (ctl_dead.robot, ctl_dead.controller) == (LIVE, STALE)
    assert ctl_dead.controller_age_s == pytest.approx(2.0)
    robot_dead = link_state(now, now - 3 * S, now - 3 * S, now - 3 * S, True, 0.5)
    assert (robot_dead.robot, robot_dead.controller) == (STALE, STALE)


def test_never_heard_is_absent_and_a_withdrawn_token_is_gone() -> None:
    now = 100 * S
    assert link_state(now, 0, 0, 0, None, 0.5).robot == ABSENT
    assert link_state(now, 0, 0, 0, None, 0.5).controller == ABSENT
    assert link_state(now, now - S, now - S, 0, False, 0.5).robot == GONE
    # a token withdrawn while states still arrive (robot restarting) is not "gone" yet
    assert link_state(now, now - 1000, now - 1000, 0, False, 0.5).robot == LIVE


def test_miss_rate_window_uses_only_recent_counters_and_restarts() -> None:
    w = MissRateWindow(2.0)
    assert w.rate() is None
    w.add(0, 1000, 0)
    w.add(1 * S, 2000, 10)
    assert w.rate() == pytest.approx(10 / 1000)
    for k in range(2, 8):  # no more misses
        w.add(k * S, 1000 * (k + 1), 10)
    assert w.rate() == pytest.approx(0.0)
    w.add(8 * S, 50, 0)  # restart_scenario: counters start over
    assert w.rate() is None
    with pytest.raises(ParameterError):
        MissRateWindow(0.0)


def test_healthy_loop_is_all_ok() -> None:
    figures = assess_health(_health(), 0.0, 1_000_000)
    assert worst([f.level for f in figures]) == OK


@pytest.mark.parametrize(
    ("change", "key", "level"),
    [
        (
            {"reflex": True, "reflex_reason": "communication_constraints_violation", "mode": "reflex"},
            "reflex",
            BAD,
        ),
        ({"mode": "estop", "reflex": True, "reflex_reason": "estop"}, "mode", BAD),
        ({"mode": "idle", "lease_holder": ""}, "mode", WARN),
        ({"success_rate": 0.95}, "success_rate", WARN),
        ({"success_rate": 0.5}, "success_rate", BAD),
        ({"success_rate_min_recent": 0.95}, "success_rate", WARN),  # a dip between two messages
        ({"consecutive_misses": 12}, "consecutive_misses", BAD),
        ({"rtt_us": LatencySummary(100, 300.0, 500.0, 950.0, 990.0, 999.0)}, "rtt", BAD),
        ({"rtt_us": LatencySummary(100, 300.0, 500.0, 600.0, 700.0, 800.0)}, "rtt", WARN),
        ({"misses": 50}, "miss_rate", BAD),
        ({"rejected": {"lease": 3}}, "stale_rejected", WARN),
    ],
)
def test_bad_figures_are_marked(change: dict[str, object], key: str, level: str) -> None:
    figures = {f.key: f for f in assess_health(_health(**change), None, 1_000_000)}
    assert figures[key].level == level


def test_recent_miss_rate_levels() -> None:
    figs = {f.key: f for f in assess_health(_health(), 0.02, 1_000_000)}
    assert figs["miss_rate_recent"].level == BAD
    figs = {f.key: f for f in assess_health(_health(), 0.002, 1_000_000)}
    assert figs["miss_rate_recent"].level == WARN


def test_thresholds_are_validated() -> None:
    with pytest.raises(ParameterError):
        HealthThresholds(miss_rate_warn=0.1, miss_rate_bad=0.01)
    with pytest.raises(ParameterError):
        HealthThresholds(success_warn=0.5, success_bad=0.9)


def test_status_banner_carries_machine_readable_state() -> None:
    now = 100 * S
    html = status_html("fr3", link_state(now, now, now, now - 3 * S, True, 0.5), "controller rabic@fr3")
    assert 'data-robot="live"' in html and 'data-controller="stale"' in html
    assert "STALE" in html and "silent for 3.0 s" in html
    assert 'data-robot="absent"' in status_html(None, None, "")
    # ids are escaped
    assert "<b>&lt;x&gt;</b>" in status_html("<x>", link_state(now, now, now, now, True, 0.5), "")


def test_health_html_rows_and_stale_flag() -> None:
    figures = assess_health(_health(mode="estop", reflex=True, reflex_reason="estop"), None, 1_000_000)
    html = health_html(figures, stale=True)
    assert 'data-key="mode" data-level="bad"' in html
    assert 'data-stale="true"' in html


def test_torque_bars_mark_the_limit() -> None:
    html = torque_bars_html(["j1", "j2"], np.array([86.0, -10.0]), np.array([87.0, 87.0]), True)
    assert html.count('data-level="bad"') == 1
    assert 'data-limited="true"' in html


def test_joint_labels_are_short() -> None:
    assert joint_labels(["fr3_joint1", "wheel_right", "wheel_left", "other"]) == [
        "j1",
        "wheel R",
        "wheel L",
        "other",
    ]
