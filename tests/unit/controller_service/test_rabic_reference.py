"""RABIC against an independent, scalar implementation of the discrete algorithm.

The reference below is written from RABIC_NOTES.md ("Discrete-time algorithm") one joint
and one scalar at a time, with none of the controller's buffers or fused updates: if the
vectorised controller and it agree to rounding on random inputs (contact, saturation,
higher Taylor orders, the tanh option, a rate limit, each anti-windup mode), the controller
computes Eqs. 4-10.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controller_service.params import LimitParams, RabicParams, load_shipped
from controller_service.rabic import RabicController
from controller_service.trajectories import SineTrajectory, paper_fr3_trajectory, paper_wmm_trajectory

DT = 1e-3


def _sig(x: float, p: float, eps: float) -> float:
    """sig^p(x) = x |x|_ε^(p−1) (sign(x)|x|^p for |x| ≥ ε)."""
    return x * max(abs(x), eps) ** (p - 1.0)


class ScalarRabic:
    """RABIC_NOTES.md's discrete algorithm, joint by joint, in plain Python floats."""

    def __init__(self, p: RabicParams, traj: SineTrajectory) -> None:
        self.p = p
        self.ev = traj.evaluator()
        n, m = p.dof, p.n_terms
        self.delta = [0.0] * n
        self.delta_dot = [0.0] * n
        self.offset = [0.0] * n  # μ∫e − e(t0)
        self.phi = [[0.0] * m for _ in range(n)]
        self.psi = [0.0] * n
        self.tau_last = [0.0] * n

    def reset(self, t: float, q: np.ndarray) -> None:
        self.ev.evaluate(t)
        for i in range(self.p.dof):
            self.delta[i] = self.delta_dot[i] = 0.0
            self.offset[i] = float(q[i] - self.ev.q[i])  # ξ1(t0) = 0
            self.phi[i] = [0.0] * self.p.n_terms
            self.psi[i] = 0.0
            self.tau_last[i] = 0.0

    def compute(self, t: float, q: np.ndarray, dq: np.ndarray, tau_ext: np.ndarray) -> list[float]:
        p = self.p
        imp, lim = p.impedance, p.limits
        self.ev.evaluate(t)
        two_l = 2.0 * p.l - 1.0
        out = []
        for i in range(p.dof):
            # Eq. 4: Mr δ̈ + Br δ̇ + Kr δ = τd − τext
            dd = imp.tau_d[i] - float(tau_ext[i]) - imp.Br[i] * self.delta_dot[i] - imp.Kr[i] * self.delta[i]
            dd /= imp.Mr[i]
            e = float(self.ev.q[i] + self.delta[i] - q[i])
            e_dot = float(self.ev.dq[i] + self.delta_dot[i] - dq[i])
            xi2 = e_dot + p.mu[i] * e
            xi1 = e + self.offset[i]
            z = xi2 + p.k1[i] * _sig(xi1, two_l, p.eps)
            gamma = [1.0] + [xi1**k for k in range(1, p.l1 + 1)] + [xi2**k for k in range(1, p.l2 + 1)]
            tau_hat = sum(g * f for g, f in zip(gamma, self.phi[i], strict=True))
            s = math.tanh(z / p.boundary_layer) if p.sign_mode == "tanh" else float(np.sign(z))
            v = (
                xi1
                + p.k1[i] * two_l * max(abs(xi1), p.eps) ** (two_l - 1.0) * xi2
                + p.k2[i] * _sig(z, two_l, p.eps)
                + tau_hat
                + self.psi[i] * s
            )
            u = p.D_hat[i] * v
            rate = lim.tau_rate_max_Nm_per_s[i] if lim.tau_rate_max_Nm_per_s else math.inf
            lo = max(-lim.tau_max_Nm[i], self.tau_last[i] - rate * DT)
            hi = min(lim.tau_max_Nm[i], self.tau_last[i] + rate * DT)
            tau = min(max(u, lo), hi)
            saturated = tau != u
            self.tau_last[i] = tau
            out.append(tau)
            # anti-windup: what a clipped joint holds (u - tau > 0: clipped from above)
            past = u - tau
            if p.anti_windup == "conditional":
                adapt = not (saturated and past * z > 0)
                integrate = not (saturated and past * e > 0)
            else:
                adapt = True
                integrate = not (p.anti_windup == "integrator" and saturated)
            # Eqs. 9-10 (explicit Euler, leakage), |φ̂| bound
            for k in range(p.n_terms):
                rate = p.rho_phi[i] * z * gamma[k] if adapt else 0.0
                f = self.phi[i][k] + DT * (rate - p.sigma_phi[i] * self.phi[i][k])
                self.phi[i][k] = min(max(f, -p.phi_bound), p.phi_bound)
            rate_psi = p.rho_psi[i] * abs(z) if adapt else 0.0
            self.psi[i] = max(0.0, self.psi[i] + DT * (rate_psi - p.sigma_psi[i] * self.psi[i]))
            if integrate:
                self.offset[i] += DT * p.mu[i] * e
            # semi-implicit Euler of the reference model
            self.delta_dot[i] += DT * dd
            self.delta[i] += DT * self.delta_dot[i]
        return out


def _variants() -> list[tuple[str, RabicParams, SineTrajectory]]:
    fr3 = load_shipped("paper_fr3_rabic")
    wmm = load_shipped("paper_wmm_rabic")
    assert isinstance(fr3, RabicParams) and isinstance(wmm, RabicParams)
    tight = LimitParams(dof=7, tau_max_Nm=(3.0,) * 4 + (1.0,) * 3, tau_rate_max_Nm_per_s=200.0)
    wmm_tight = LimitParams(dof=9, tau_max_Nm=(1.0, 1.0, 3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 1.0))
    return [
        ("fr3", fr3, paper_fr3_trajectory()),
        ("wmm", wmm, paper_wmm_trajectory()),
        ("fr3-saturating", dataclasses.replace(fr3, limits=tight), paper_fr3_trajectory()),
        (
            "fr3-saturating-integrator",
            dataclasses.replace(fr3, limits=tight, anti_windup="integrator"),
            paper_fr3_trajectory(),
        ),
        (
            "wmm-saturating-paper-literal",
            dataclasses.replace(wmm, limits=wmm_tight, anti_windup="none"),
            paper_wmm_trajectory(),
        ),
        ("wmm-saturating", dataclasses.replace(wmm, limits=wmm_tight), paper_wmm_trajectory()),
        (
            "fr3-orders-2-3-tanh",
            dataclasses.replace(fr3, l1=2, l2=3, sign_mode="tanh"),
            paper_fr3_trajectory(),
        ),
        ("wmm-l0.75-bounded", dataclasses.replace(wmm, l=0.75, phi_bound=0.3), paper_wmm_trajectory()),
    ]


@pytest.mark.parametrize(("name", "params", "traj"), _variants(), ids=[v[0] for v in _variants()])
def test_controller_equals_scalar_reference(name: str, params: RabicParams, traj: SineTrajectory) -> None:
    rng = np.random.default_rng(7)
    n = params.dof
    ctrl = RabicController(params, traj, DT)
    ref = ScalarRabic(params, traj)
    ev = traj.evaluator()
    ev.evaluate(0.0)
    q, dq = ev.q + rng.normal(0, 0.02, n), ev.dq.copy()
    ctrl.reset(0.0, q, dq, align_reference=False)
    ref.reset(0.0, q)
    saturated_steps = 0
    for k in range(3000):
        t = k * DT
        ev.evaluate(t)
        # a robot that lags its reference, with contact torques switching on and off
        q = ev.q + 0.05 * np.sin(0.7 * t + np.arange(n)) + rng.normal(0, 1e-3, n)
        dq = ev.dq + rng.normal(0, 0.05, n)
        tau_ext = (rng.normal(0, 3.0, n) if (k // 400) % 2 else np.zeros(n)).astype(np.float64)
        got = ctrl.compute(t, q, dq, tau_ext)
        want = ref.compute(t, q, dq, tau_ext)
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11, err_msg=f"{name}: τ at step {k}")
        saturated_steps += bool(ctrl.limiter.any_limited)
    np.testing.assert_allclose(ctrl.phi_hat, np.array(ref.phi), rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(ctrl.psi_hat, np.array(ref.psi), rtol=1e-10, atol=1e-11)
    if "saturating" in name:
        assert saturated_steps > 500, "the saturating variants must exercise the limiter and anti-windup"
