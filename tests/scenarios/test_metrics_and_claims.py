"""Metrics measured from the impact, saturation counted where it happens, and the claims,
on synthetic logs and metrics (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from rabic_scenarios.claims import (
    CLAIMS,
    evaluate,
    pd_keeps_pressing_heavy_box,
    rabic_adaptation_bounded,
    rabic_force_falls_after_impact,
    saturation_counted,
)
from rabic_scenarios.metrics import compute_metrics
from rabic_scenarios.plots import limited_mask
from rabic_scenarios.runlog import RunLog

DT = 1e-3


def _log(force: np.ndarray, dof: int = 2) -> RunLog:
    log = RunLog(steps=force.size, dof=dof, n_terms=3)
    log.t_s[:] = np.arange(force.size) * DT
    log.contact_force[:] = force
    return log


def test_force_figures_are_measured_from_the_impact() -> None:
    t = np.arange(5000) * DT
    f = np.zeros_like(t)
    f[(t >= 1.0) & (t < 1.05)] = 100.0  # impact
    f[(t >= 1.05) & (t < 2.5)] = 20.0
    f[t >= 2.5] = 5.0
    f[(t >= 3.5) & (t < 3.51)] = 30.0  # a later spike
    m = compute_metrics(_log(f), DT)
    assert m["impact_time_s"] == pytest.approx(1.0)
    assert m["impact_peak_force_N"] == 100.0
    assert m["post_impact_mean_force_N"] == pytest.approx(20.0)  # [1.1, 2.1)
    assert m["second_post_impact_mean_force_N"] == pytest.approx((0.4 * 20 + 0.6 * 5) / 1.0)  # [2.1, 3.1)
    assert m["post_impact_max_force_N"] == 30.0  # from 1.2 s on
    assert m["last_1s_mean_force_N"] == pytest.approx(5.0)
    w = m["force_windows_N"]
    assert [x["start_s"] for x in w[:3]] == pytest.approx([1.1, 1.6, 2.1])
    assert w[0]["mean"] == pytest.approx(20.0) and w[0]["max"] == 20.0
    assert w[2]["mean"] == pytest.approx((0.4 * 20 + 0.1 * 5) / 0.5)  # [2.1, 2.6)
    # the old definition lives on under its new name: the 1 s after the overall peak
    assert m["post_peak_mean_force_N"] == pytest.approx(0.05 * 100 + 0.95 * 20)
    assert m["metrics_version"] == 2


def test_no_contact_gives_zero_force_figures() -> None:
    m = compute_metrics(_log(np.zeros(1000)), DT)
    assert m["impact_time_s"] is None and m["impact_peak_force_N"] == 0.0
    assert m["force_windows_N"] == [] and m["post_impact_mean_force_N"] == 0.0


def test_saturation_is_counted_where_it_happens() -> None:
    log = _log(np.zeros(1000))
    limit = (8.0, 12.0)
    # joint 0: the controller's limiter clipped 100 commands; the robot applied them as sent
    log.ctrl_limited[100:200, 0] = True
    log.tau_cmd[100:200, 0] = 8.0
    log.tau_applied[101:201, 0] = 8.0
    # joint 1: the controller sent 15 Nm, the robot clipped to 12 (50 steps)
    log.tau_cmd[300:350, 1] = 15.0
    log.tau_applied[301:351, 1] = 12.0
    m = compute_metrics(log, DT, limit)
    assert m["controller_limited_steps"] == [100, 0]
    assert m["robot_clipped_steps"] == [0, 50]
    assert m["torque_limited_steps"] == [100, 50]
    assert m["torque_at_limit_steps"] == [100, 50]
    assert m["robot_torque_limited_flag_steps"] == 0
    assert saturation_counted({**m, "scenario": "x", "joint_names": ["a", "b"]}).holds
    assert limited_mask(log).sum(axis=0).tolist() == [100, 50]


def test_adaptive_max_abs_per_joint() -> None:
    log = _log(np.zeros(10))
    log.phi_hat[3, 1, 2] = -7.0
    log.psi_hat[5, 0] = 0.4
    m = compute_metrics(log, DT)
    assert m["adaptive_max_abs"] == {"phi_hat": [0.0, 7.0], "psi_hat": [0.4, 0.0]}
    assert rabic_adaptation_bounded(m).holds
    assert not rabic_adaptation_bounded({"adaptive_max_abs": {"phi_hat": [60.0], "psi_hat": [0.1]}}).holds


def test_claims_report_the_figures_that_fail() -> None:
    falls = {
        "scenario": "B.3",
        "impact_peak_force_N": 130.0,
        "post_impact_max_force_N": 270.0,  # the force rose after the impact
        "post_impact_mean_force_N": 60.0,
        "second_post_impact_mean_force_N": 20.0,
        "final_contact_force_N": 0.0,
    }
    r = rabic_force_falls_after_impact(falls)
    assert not r.holds
    assert [f.name for f in r.failing()] == ["post_impact_max_force_N / impact_peak"]
    assert "FAIL rabic_force_falls_after_impact [B.3]" in r.text() and "2.077 <= 1" in r.text()
    pressing = {"last_1s_mean_force_N": 90.0, "post_impact_mean_force_N": 170.0}
    assert pd_keeps_pressing_heavy_box(pressing).holds
    missing = pd_keeps_pressing_heavy_box({})
    assert not missing.holds and missing.figures[0].value is None


def test_evaluate_runs_only_the_claims_whose_runs_are_there() -> None:
    assert evaluate({}) == []
    runs = {"B.1": {"scenario": "B.1", "adaptive_max_abs": {"phi_hat": [1.0], "psi_hat": [0.0]}}}
    names = {r.name for r in evaluate(runs, [s for s in CLAIMS if s.roles == ("B.1",)])}
    assert names == {"rabic_force_falls_after_impact", "rabic_adaptation_bounded", "saturation_counted"}
