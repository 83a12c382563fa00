"""RABIC on a 1-DoF plant with unknown inertia, gravity and a bounded disturbance."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controller_service.params import ImpedanceParams, LimitParams, RabicParams, load_shipped
from controller_service.rabic import RabicController
from controller_service.trajectories import SineTrajectory, paper_fr3_trajectory

DT = 1e-3


def one_dof_params(k1: float, k2: float, **kw: object) -> RabicParams:
    return RabicParams(
        name="test",
        dof=1,
        impedance=ImpedanceParams(dof=1, Mr=(1.0,), Br=(20.0,), Kr=(1.0,), tau_d=(0.0,)),
        limits=LimitParams(dof=1, tau_max_Nm=(200.0,)),
        k1=(k1,),
        k2=(k2,),
        mu=(5.0,),
        rho_phi=(50.0,),
        rho_psi=(0.1,),
        sigma_phi=(0.005,),
        sigma_psi=(0.005,),
        D_hat=(1.0,),
        **kw,  # type: ignore[arg-type]
    )


SINE = SineTrajectory(
    name="sine",
    offset_rad=(0.2,),
    amplitude_rad=(0.5,),
    omega_rad_per_s=(1.0,),
    smooth_start=(False,),
)


def simulate(params: RabicParams, seconds: float = 20.0) -> dict[str, np.ndarray]:
    """Plant: D θ̈ = τ − m g l sin θ − b θ̇ + d(t), with D, m g l, b, d unknown to the controller."""
    ctrl = RabicController(params, SINE, DT)
    inertia, mgl, damping = 2.5, 4.0, 0.3
    q = np.array([0.2])
    dq = np.array([0.5])
    ctrl.reset(0.0, q, dq)
    steps = int(seconds / DT)
    e = np.zeros(steps)
    v = np.zeros(steps)
    tau = np.zeros(steps)
    tau_ext = np.zeros(1)
    for k in range(steps):
        t = k * DT
        u = ctrl.compute(t, q, dq, tau_ext)[0]
        dist = 0.8 * math.sin(3.0 * t) + 0.3 * math.copysign(1.0, math.sin(0.7 * t))
        ddq = (u - mgl * math.sin(q[0]) - damping * dq[0] + dist) / inertia
        dq = dq + DT * ddq
        q = q + DT * dq
        e[k] = ctrl.e[0]
        v[k] = ctrl.lyapunov()[0]
        tau[k] = u
    return {"e": e, "V": v, "tau": tau}


def test_tracks_reference_with_unknown_dynamics() -> None:
    out = simulate(one_dof_params(2.0, 2.0))
    tail = np.abs(out["e"][-5000:])
    assert np.all(np.isfinite(out["e"]))
    assert tail.max() < 0.05, f"ultimate |e| {tail.max():.4f} rad"


def test_ultimate_bound_shrinks_with_gains() -> None:
    low = np.abs(simulate(one_dof_params(1.0, 1.0))["e"][-5000:]).max()
    high = np.abs(simulate(one_dof_params(8.0, 8.0))["e"][-5000:]).max()
    assert high < 0.7 * low, f"bound {low:.4g} -> {high:.4g} rad"


def test_lyapunov_function_stays_bounded() -> None:
    out = simulate(one_dof_params(2.0, 2.0), seconds=30.0)
    v = out["V"]
    assert np.all(np.isfinite(v))
    # practical stability: V does not grow in the second half of the run
    assert v[len(v) // 2 :].max() <= 1.5 * v[: len(v) // 2].max() + 1e-6


@pytest.mark.parametrize("l_exp", [0.6, 0.75, 0.999])
def test_no_nan_at_zero_xi1_and_z(l_exp: float) -> None:
    ctrl = RabicController(one_dof_params(2.0, 2.0, l=l_exp), SINE, DT)
    q = np.array([0.2])
    dq = np.array([0.5])
    ctrl.reset(0.0, q, dq)  # aligned: e = ξ1 = ξ2 = z = 0 exactly
    tau = ctrl.compute(0.0, q, dq, np.zeros(1))
    assert ctrl.xi1[0] == 0.0 and ctrl.z[0] == 0.0
    assert np.all(np.isfinite(tau)) and abs(tau[0]) < 1e-9
    assert np.all(np.isfinite(ctrl.phi_hat)) and np.all(np.isfinite(ctrl.psi_hat))


def test_restart_on_moving_robot_has_no_torque_jump() -> None:
    params = load_shipped("paper_fr3_rabic")
    assert isinstance(params, RabicParams)
    ctrl = RabicController(params, paper_fr3_trajectory(), DT)
    rng = np.random.default_rng(1)
    q = np.array([0.3, 0.38, 1.01, -2.3, -0.51, 2.45, 1.17]) + rng.normal(0, 0.05, 7)
    dq = rng.normal(0, 0.3, 7)
    tau_prev = rng.normal(0, 2.0, 7)
    ctrl.reset(7.3, q, dq, tau_prev)
    tau = ctrl.compute(7.3, q, dq, np.zeros(7)).copy()
    # the rate limiter (1000 Nm/s) bounds the first step relative to what the robot applied
    assert np.max(np.abs(tau - tau_prev)) <= 1.0 + 1e-9
    # and with e = ξ = z = 0 the law itself asks for almost nothing
    assert np.max(np.abs(ctrl.e)) < 1e-12


def test_psi_hat_never_negative_and_phi_bound_clamps() -> None:
    ctrl = RabicController(one_dof_params(2.0, 2.0, phi_bound=0.5), SINE, DT)
    q, dq = np.array([1.0]), np.array([0.0])
    ctrl.reset(0.0, np.array([0.2]), np.array([0.5]))
    for k in range(3000):
        ctrl.compute(k * DT, q, dq, np.zeros(1))
    assert np.all(ctrl.psi_hat >= 0.0)
    assert np.max(np.abs(ctrl.phi_hat)) <= 0.5


def test_anti_windup_freezes_integral_under_saturation() -> None:
    params = one_dof_params(2.0, 2.0)
    limited = RabicParams(
        **{
            **{f: getattr(params, f) for f in params.__dataclass_fields__},
            "limits": LimitParams(dof=1, tau_max_Nm=(0.5,)),
        }
    )
    ctrl = RabicController(limited, SINE, DT)
    q, dq = np.array([2.0]), np.array([0.0])
    ctrl.reset(0.0, np.array([0.2]), np.array([0.5]))
    ctrl.compute(0.0, q, dq, np.zeros(1))
    before = ctrl.xi1_offset.copy()
    for k in range(1, 500):
        ctrl.compute(k * DT, q, dq, np.zeros(1))
        assert ctrl.limiter.limited[0]
    np.testing.assert_array_equal(ctrl.xi1_offset, before)


@pytest.mark.parametrize("mode", ["none", "integrator", "conditional"])
def test_adaptation_against_a_limit(mode: str) -> None:
    """A joint held at its limit by a robot that cannot move (q fixed far from θr).

    The paper's laws (``"none"``, and ``"integrator"``, which holds only ∫e) wind φ̂ and ψ̂
    up without changing the applied torque; conditional integration holds them, up to the
    leakage, while z pushes the command into the limit.
    """
    params = one_dof_params(2.0, 2.0, anti_windup=mode)
    limited = dataclasses.replace(params, limits=LimitParams(dof=1, tau_max_Nm=(0.5,)))
    ctrl = RabicController(limited, SINE, DT)
    q, dq = np.array([-2.0]), np.array([0.0])  # far below θr: z > 0, the law asks for +
    ctrl.reset(0.0, np.array([0.2]), np.array([0.5]))
    ctrl.compute(0.0, q, dq, np.zeros(1))
    phi0, psi0 = ctrl.phi_hat.copy(), ctrl.psi_hat.copy()
    for k in range(1, 2000):
        tau = ctrl.compute(k * DT, q, dq, np.zeros(1))
        assert tau[0] == 0.5 and ctrl.z[0] > 0
    growth = float(np.max(np.abs(ctrl.phi_hat - phi0)))
    if mode == "conditional":
        assert growth < 1e-3 * float(np.max(np.abs(phi0)) + 1.0)
        assert ctrl.psi_hat[0] <= psi0[0]
    else:
        assert growth > 10.0 and ctrl.psi_hat[0] > psi0[0]


def test_conditional_integration_keeps_adapting_off_the_limit() -> None:
    """A clipped joint whose z points back off the limit keeps adapting (it helps leave it)."""
    params = one_dof_params(2.0, 2.0, anti_windup="conditional")
    limited = dataclasses.replace(params, limits=LimitParams(dof=1, tau_max_Nm=(0.5,)))
    ctrl = RabicController(limited, SINE, DT)
    ctrl.reset(0.0, np.array([0.2]), np.array([0.5]))
    ctrl.compute(0.0, np.array([0.2]), np.array([0.5]), np.zeros(1))
    ctrl._phi[0] = 100.0  # a large constant estimate: v > 0.5, clipped from above, though z < 0
    q = np.array([1.5])  # above θr: z < 0
    before = ctrl.phi_hat[0, 0]
    ctrl.compute(DT, q, np.array([0.5]), np.zeros(1))
    assert ctrl.limiter.limited[0] and ctrl.tau[0] == 0.5 and ctrl.z[0] < 0
    assert ctrl.phi_hat[0, 0] < before * (1 - DT * 0.005) - 1e-9  # the z γ term acted


def test_old_boolean_anti_windup_is_read() -> None:
    assert one_dof_params(1.0, 1.0, anti_windup=True).anti_windup == "integrator"
    assert one_dof_params(1.0, 1.0, anti_windup=False).anti_windup == "none"
    with pytest.raises(ValueError, match="anti_windup"):
        one_dof_params(1.0, 1.0, anti_windup="clamp")


@pytest.mark.parametrize(("gap", "periods"), [(3, 3), (50, 10)])
def test_a_tick_after_skipped_periods_integrates_over_them(gap: int, periods: int) -> None:
    """A state ``gap`` periods after the last (the robot skipped ticks, or the node answered
    only the newest queued state) advances the reference model, ∫e and the estimates over
    those periods (capped at MAX_PERIODS_PER_TICK), as one tick of a controller whose period
    is that long does: the integrators keep to the robot's clock."""
    p = load_shipped("paper_fr3_rabic")
    assert isinstance(p, RabicParams)
    p = dataclasses.replace(p, limits=LimitParams(dof=7, tau_max_Nm=(500.0,) * 7))  # no clipping
    traj = paper_fr3_trajectory()
    skipping = RabicController(p, traj, DT)
    long_period = RabicController(p, traj, periods * DT)
    ev = traj.evaluator()
    rng = np.random.default_rng(3)
    ev.evaluate(0.0)
    skipping.reset(0.0, ev.q + 0.01, ev.dq)
    for k in range(200):  # a contact: every integrator moving
        ev.evaluate(k * DT)
        skipping.compute(k * DT, ev.q + 0.02 * math.sin(k * DT), ev.dq, rng.normal(0.0, 2.0, 7))
    t = (199 + gap) * DT
    long_period._rows[...] = skipping._rows  # the same state, its last tick one long period ago
    long_period._t_last = t - periods * DT
    ev.evaluate(t)
    args = (t, ev.q + 0.03, ev.dq + 0.1, np.full(7, 1.5))
    np.testing.assert_allclose(skipping.compute(*args), long_period.compute(*args), rtol=1e-12, atol=1e-12)
    for name in ("phi_hat", "psi_hat", "xi1_offset", "theta_r", "z"):
        got, want = getattr(skipping, name), getattr(long_period, name)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14, err_msg=name)
    np.testing.assert_allclose(skipping.reference.state, long_period.reference.state, rtol=1e-12, atol=1e-14)
    # and the next tick, one period on, is an ordinary one again
    before = skipping.xi1_offset.copy()
    skipping.compute(t + DT, *args[1:])
    np.testing.assert_allclose(skipping.xi1_offset - before, DT * np.asarray(p.mu) * skipping.e, rtol=1e-9)
