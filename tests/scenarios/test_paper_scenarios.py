"""The paper's scenarios A-D, in-process and deterministic: the acceptance of the core.

Each run is deterministic (1 ms steps, same initial state), so the thresholds are the
paper's qualitative outcomes stated as inequalities, not values fitted to one run:
- A (PD, WMM): light boxes are knocked over; the 20 kg box is pushed but not toppled.
- B (RABIC, WMM): after the impact peak the contact force decays (relative to PD's and to
  its own peak); with light boxes RABIC presses no harder than PD.
- C vs D (FR3): RABIC's joint-1 external torque peaks lower than PD's and relaxes after
  its peak (the paper: −4.578 → above −3.25 Nm, i.e. ≤ 70 % of the peak).
- Free space: RABIC tracks its reference within 0.02 rad RMS on every arm joint.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from rabic_contract.robot import RobotMeta
from rabic_scenarios.catalog import SCENARIOS, get_scenario
from rabic_scenarios.runner import RunOptions, run_inprocess

pytestmark = pytest.mark.scenarios

_cache: dict[tuple[str, bool], dict[str, Any]] = {}


def metrics(name: str, no_obstacle: bool = False) -> dict[str, Any]:
    key = (name, no_obstacle)
    if key not in _cache:
        _cache[key] = run_inprocess(
            get_scenario(name), None, RunOptions(no_obstacle=no_obstacle, write_outputs=False)
        )
    return _cache[key]


@pytest.mark.parametrize("name", ["A.1", "A.2"])
def test_pd_knocks_light_boxes_over(name: str) -> None:
    assert metrics(name)["box_toppled"] is True


def test_pd_pushes_the_heavy_box_without_toppling_it() -> None:
    m = metrics("A.3")
    assert m["box_displacement_m"] > 0.01
    assert m["box_toppled"] is False


def test_pd_keeps_pressing_the_heavy_box() -> None:
    m = metrics("A.3")
    assert m["final_contact_force_N"] >= 0.5 * m["peak_contact_force_N"]


def test_rabic_force_decays_on_the_heavy_box() -> None:
    a3, b3 = metrics("A.3"), metrics("B.3")
    assert b3["post_impact_mean_force_N"] <= 0.3 * a3["post_impact_mean_force_N"]
    assert b3["final_contact_force_N"] <= 0.1 * b3["peak_contact_force_N"]
    assert b3["box_toppled"] is False


@pytest.mark.parametrize(("pd", "rabic"), [("A.1", "B.1"), ("A.2", "B.2")])
def test_rabic_presses_light_boxes_no_harder_than_pd(pd: str, rabic: str) -> None:
    assert metrics(rabic)["post_impact_mean_force_N"] <= metrics(pd)["post_impact_mean_force_N"]


def test_rabic_relaxes_the_fr3_joint1_collision_torque() -> None:
    c, d = metrics("C"), metrics("D")
    assert c["impact_time_s"] is not None and d["impact_time_s"] is not None
    peak_c, peak_d = c["peak_abs_tau_ext_Nm"][0], d["peak_abs_tau_ext_Nm"][0]
    assert peak_d < peak_c
    assert d["post_peak_mean_abs_tau_ext_Nm"][0] <= 0.70 * peak_d
    assert d["post_peak_mean_abs_tau_ext_Nm"][0] <= 0.75 * c["post_peak_mean_abs_tau_ext_Nm"][0]
    # robot-on-environment sign: the arm sweeps joint 1 negative into the box
    assert d["signed_peak_tau_ext_Nm"][0] < 0 and c["signed_peak_tau_ext_Nm"][0] < 0


@pytest.mark.parametrize(("name", "arm"), [("B.1", slice(2, 9)), ("D", slice(0, 7))])
def test_rabic_tracks_in_free_space(name: str, arm: slice) -> None:
    m = metrics(name, no_obstacle=True)
    assert m["peak_contact_force_N"] == 0.0
    rms = np.asarray(m["tracking_rms_rad"]["ref"])[arm]
    assert np.all(rms < 0.02), f"RMS of θr − θ: {rms}"


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_signal_finite_and_torques_within_limits(name: str) -> None:
    m = metrics(name)
    assert m["all_finite"] is True
    from rabic_scenarios.factories import make_backend

    sc = get_scenario(name)
    backend = make_backend(sc.model, sc.name, sc.box_mass_kg)
    meta: RobotMeta = backend.meta
    backend.close()
    assert np.all(np.asarray(m["peak_abs_tau_Nm"]) <= np.asarray(meta.tau_max_Nm) + 1e-9)


def test_runs_are_deterministic() -> None:
    a = run_inprocess(get_scenario("C"), None, RunOptions(duration_s=1.0, write_outputs=False))
    b = run_inprocess(get_scenario("C"), None, RunOptions(duration_s=1.0, write_outputs=False))
    for m in (a, b):
        m.pop("wall_s")
        m.pop("realtime_factor")
    assert a == b
