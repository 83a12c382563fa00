"""Reference model, limiter and trajectories."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from controller_service.impedance import ReferenceModel
from controller_service.limits import limiter_for
from controller_service.params import ImpedanceParams, LimitParams, RabicParams
from controller_service.rabic import RabicController
from controller_service.trajectories import SineTrajectory, paper_fr3_trajectory, paper_wmm_trajectory

DT = 1e-3


def _rabic(imp: ImpedanceParams, traj: SineTrajectory) -> RabicController:
    """RABIC with impedance ``imp``, no torque limit to speak of, generic gains (the
    reference model of Eq. 4 does not depend on them)."""
    n = imp.dof
    params = RabicParams(
        name="parts",
        dof=n,
        impedance=imp,
        limits=LimitParams(dof=n, tau_max_Nm=(500.0,) * n),
        k1=(5.0,) * n,
        k2=(5.0,) * n,
        mu=(5.0,) * n,
        rho_phi=(1.0,) * n,
        rho_psi=(0.1,) * n,
        sigma_phi=(0.005,) * n,
        sigma_psi=(0.005,) * n,
        D_hat=(1.0,) * n,
    )
    ctrl = RabicController(params, traj, DT)
    ctrl.reset(0.0, np.zeros(n), np.zeros(n), align_reference=False)  # δ = δ̇ = 0
    return ctrl


def _held(n: int, offset: float = 0.0) -> SineTrajectory:
    return SineTrajectory("held", (offset,) * n, (0.0,) * n, (0.0,) * n, (False,) * n)


def _run_reference(ctrl: RabicController, tau_ext: np.ndarray, steps: int) -> None:
    """Steps of the controller on a robot at rest at zero: δ follows Eq. 4 alone."""
    q = np.zeros(ctrl.dof)
    for k in range(steps):
        ctrl.compute(k * DT, q, q, tau_ext)


def test_reference_equals_desired_without_contact() -> None:
    imp = ImpedanceParams(dof=2, Mr=(1.0, 1.0), Br=(20.0, 6.0), Kr=(1.0, 10.0), tau_d=(0.0, 0.0))
    traj = SineTrajectory("sine", (0.3, -1.0), (0.2, 0.1), (1.0, 2.0), (False, False))
    ctrl = _rabic(imp, traj)
    _run_reference(ctrl, np.zeros(2), 1000)
    np.testing.assert_array_equal(ctrl.theta_r, ctrl.theta_d)
    np.testing.assert_array_equal(ctrl.reference.state, np.zeros((3, 2)))


def test_reference_yields_to_external_torque() -> None:
    # steady state of Mr δ̈ + Br δ̇ + Kr δ = −τext:  δ = −τext / Kr (moves away from the obstacle)
    ctrl = _rabic(ImpedanceParams(dof=1, Mr=(1.0,), Br=(6.0,), Kr=(10.0,), tau_d=(0.0,)), _held(1))
    _run_reference(ctrl, np.array([2.0]), 20000)
    assert abs(ctrl.reference.delta[0] - (-0.2)) < 1e-4
    assert abs(ctrl.theta_r[0] - (-0.2)) < 1e-4  # θr = θd + δ, θd = 0


def test_limiter_saturation_and_rate() -> None:
    lim = limiter_for(LimitParams(dof=2, tau_max_Nm=(5.0, 2.0), tau_rate_max_Nm_per_s=1000.0), DT)
    lim.reset(np.array([0.0, 1.9]))
    out = lim.limit(np.array([3.0, 9.0]))
    np.testing.assert_allclose(out, [1.0, 2.0])
    assert lim.limited.tolist() == [True, True]
    out = lim.limit(np.array([1.5, 2.0]))
    np.testing.assert_allclose(out, [1.5, 2.0])
    assert not lim.any_limited
    free = limiter_for(LimitParams(dof=1, tau_max_Nm=(5.0,)), DT)
    assert free.limit(np.array([-7.0]))[0] == -5.0 and free.any_limited


def test_trajectory_derivatives_by_finite_differences() -> None:
    for traj in (paper_wmm_trajectory(), paper_fr3_trajectory()):
        ev = traj.evaluator()
        h = 1e-5
        for t in (0.0, 0.37, 4.2, 13.2):
            ev.evaluate(t + h)
            qp, dqp = ev.q.copy(), ev.dq.copy()
            ev.evaluate(max(t - h, 0.0))
            qm, dqm = ev.q.copy(), ev.dq.copy()
            span = t + h - max(t - h, 0.0)
            ev.evaluate(t)
            np.testing.assert_allclose(ev.dq, (qp - qm) / span, atol=1e-4)
            np.testing.assert_allclose(ev.ddq, (dqp - dqm) / span, atol=1e-3)


def test_paper_trajectories_values() -> None:
    ev = paper_wmm_trajectory().evaluator()
    ev.evaluate(0.0)
    np.testing.assert_allclose(ev.q, [0, 0, 0, 0, 1.7, -2.35, 0, 2.35, 0.23], atol=1e-12)
    np.testing.assert_allclose(ev.dq[:3], [8 * 0.2 * np.pi / 2.5] * 2 + [1.2 * 0.3 * np.pi / 2.5])
    ev = paper_fr3_trajectory().evaluator()
    ev.evaluate(5.0)
    w = 2 * np.pi / 20
    expected = 0.7 * np.sin(w * 5) * (1 - np.exp(-w * 5) * (1 + w * 5))
    np.testing.assert_allclose(ev.q, [expected, 0.38, 1.01, -2.3, -0.51, 2.45, 1.17])


def test_math_imports_nothing_but_numpy() -> None:
    code = (
        "import sys\n"
        "import controller_service.rabic, controller_service.pd, controller_service.base\n"
        "import controller_service.params, controller_service.trajectories\n"
        "bad = [m for m in ('zenoh', 'mujoco', 'viser', 'msgpack', 'matplotlib') if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_scalar_trajectory_path_equals_the_vectorised_one() -> None:
    # the paper's FR3 sweep moves one smooth-start joint: evaluated with scalar math alone
    ev = paper_fr3_trajectory().evaluator()
    assert ev._scalar_only
    ref = paper_fr3_trajectory().evaluator()
    for k in range(0, 20000, 7):
        t = k * 1e-3
        ev.evaluate(t)
        ref._evaluate_vectorised(t)
        np.testing.assert_allclose(ev.out, ref.out, rtol=1e-15, atol=1e-15)
    # a trajectory with a moving joint without smooth start keeps the vectorised path
    assert not paper_wmm_trajectory().evaluator()._scalar_only


def test_evaluator_and_reference_write_into_given_buffers() -> None:
    buf = np.full((9, 7), np.nan)
    ev = paper_fr3_trajectory().evaluator(out=buf[:3])
    ev.evaluate(1.0)
    assert np.shares_memory(ev.q, buf) and np.all(np.isfinite(buf[:3]))
    imp = ImpedanceParams(dof=7, Mr=(2.0,) * 7, Br=(20.0,) * 7, Kr=(1.0,) * 7, tau_d=(0.5,) * 7)
    model = ReferenceModel(imp, ref=buf[3:6], state=buf[6:])
    assert model.theta_r.base is buf and model.delta.base is buf
    np.testing.assert_array_equal(buf[3:], 0.0)  # both cleared
    assert model.joint_coefficients() == [(-0.5, -10.0, 0.5, 0.25)] * 7  # −Kr/Mr, −Br/Mr, 1/Mr, τd/Mr


def test_reference_with_non_unit_inertia_and_desired_torque() -> None:
    # steady state of Mr δ̈ + Br δ̇ + Kr δ = τd − τext:  δ = (τd − τext) / Kr
    ctrl = _rabic(ImpedanceParams(dof=1, Mr=(2.0,), Br=(6.0,), Kr=(10.0,), tau_d=(1.0,)), _held(1))
    _run_reference(ctrl, np.array([3.0]), 40000)
    assert abs(ctrl.reference.delta[0] - (1.0 - 3.0) / 10.0) < 1e-4


def test_limiter_limit_leaves_its_input_and_writes_last() -> None:
    last = np.zeros(2)
    lim = limiter_for(
        LimitParams(dof=2, tau_max_Nm=(5.0, 2.0), tau_rate_max_Nm_per_s=1000.0), DT, last_Nm=last
    )
    tau = np.array([3.0, -0.5])
    out = lim.limit(tau)
    assert out is last and lim.last_Nm is last
    np.testing.assert_array_equal(tau, [3.0, -0.5])
    np.testing.assert_array_equal(last, [1.0, -0.5])
    assert lim.limited.tolist() == [True, False] and lim.any_limited


def test_limiter_equals_the_textbook_clamp() -> None:
    params = LimitParams(dof=2, tau_max_Nm=(5.0, 2.0), tau_rate_max_Nm_per_s=1000.0)
    lim = limiter_for(params, DT)
    rng = np.random.default_rng(5)
    tau_max, step = np.array([5.0, 2.0]), 1000.0 * DT
    for _ in range(500):
        last = lim.last_Nm.copy()
        tau = last + rng.normal(0.0, 2.0, 2)
        expected = np.clip(tau, np.maximum(last - step, -tau_max), np.minimum(last + step, tau_max))
        np.testing.assert_array_equal(lim.limit(tau), expected)
        assert lim.limited.tolist() == (expected != tau).tolist()
