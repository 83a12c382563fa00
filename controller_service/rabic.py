"""Robust Adaptive Backstepping Impedance Control (RABIC), Eqs. 6-10, vectorised over joints.

One tick (all joints at once; RABIC_NOTES.md "Discrete-time algorithm")::

    δ̈ = (τd − τext − Br δ̇ − Kr δ) / Mr                      reference model, Eq. 4
    e = θr − θ ;  ė = θ̇r − θ̇ ;  ξ2 = ė + μ e ;  ξ1 = ∫ξ2 = (e − e0) + μ ∫e
    z = ξ2 + k1 sig^(2l−1)(ξ1)
    γ = [1, ξ1..ξ1^l1, ξ2..ξ2^l2] ;  τ̂ = γ·φ̂                 Taylor estimator, Eqs. 7-8 (ξ20 = 0)
    v = ξ1 + k1 (2l−1) |ξ1|_ε^(2l−2) ξ2 + k2 sig^(2l−1)(z) + τ̂ + ψ̂ sign(z)       Eq. 6
    τ = limit(D̂ v)
    φ̂ += Δt (ρφ z γ − σφ φ̂) ;  ψ̂ = max(0, ψ̂ + Δt (ρψ |z| − σψ ψ̂))                  Eqs. 9-10
    ∫e += Δt e  (frozen on saturated joints when anti-windup is on)

Corrections of RABIC_NOTES.md: ``|ξ1|^(2(l−1))`` (even, regularised: ``|x|_ε = max(|x|, ε)``),
``l ∈ (½, 1)``, signed powers ``sig^p(x) = sign(x)|x|^p`` (Remark 1), ``ξ20 = 0``.
The signed powers are computed as ``sig^p(x) = x · |x|_ε^(p−1)``: identical for |x| ≥ ε and
linear (no infinite slope) inside ±ε.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller_service.impedance import ReferenceModel
from controller_service.limits import TorqueLimiter
from controller_service.params import RabicParams
from controller_service.trajectories import SineTrajectory

FloatArray = NDArray[np.float64]


class RabicController:
    """RABIC for n joints. Owns its state and output buffers (overwritten each tick).

    Attributes (all shape (dof,) unless stated, valid after :meth:`compute`):
        theta_d, theta_r: desired and reference positions [rad].
        e: θr − θ [rad].  xi1, xi2, z: the backstepping variables.
        phi_hat: Taylor coefficients φ̂, shape (dof, n_terms) (a transposed view).
        psi_hat: ψ̂.  gamma: regressor γ, shape (n_terms, dof).  tau_hat: γ·φ̂.
        xi1_offset: μ∫e − e0, so that ξ1 = e + xi1_offset.
        tau: the limited torque command [N m] (the limiter's memory of its last output too:
            read, do not modify).

    θd, θr, τ, z, γ and the integrator states and increments are rows of one array (see
    ``__init__``): neighbouring rows are updated by single numpy calls, and a logger copies
    all outputs with one slice assignment.
    """

    kind = "rabic"

    def __init__(self, params: RabicParams, trajectory: SineTrajectory, dt_s: float) -> None:
        if trajectory.dof != params.dof:
            raise ValueError(f"trajectory has {trajectory.dof} joints, params {params.dof}")
        n, m = params.dof, params.n_terms
        self.params = params
        self.dof = n
        self.dt_s = dt_s
        self.trajectory = trajectory
        # One array of rows (each of length dof):
        #   θd, θ̇d, θ̈d | θr, θ̇r, θ̈r | τ | z | γ = [1, ξ1^1..ξ1^l1, ξ2^1..ξ2^l2] (m rows)
        #   | states: φ̂ (m rows), ψ̂, xi1_offset = μ∫e − e0 (so that ξ1 = e + xi1_offset)
        #   | their increments: Δt ρφ z γ (m rows), Δt ρψ |z|, Δt μ e
        # The trajectory, the reference model and the limiter write into their rows; ξ1 and
        # ξ2 live in their γ rows. Eqs. 9-10 and the ∫e update are then one multiply of
        # [states; increments] by [1 − Δt σ; Δt ρ] (1 where a row needs no factor) and one add.
        self._rows = np.zeros((3 * m + 12, n))
        rows = self._rows
        self._traj = trajectory.evaluator(out=rows[0:3])
        self.reference = ReferenceModel(params.impedance, ref=rows[3:6])
        self.limiter = TorqueLimiter(params.limits, dt_s, last_Nm=rows[6])
        f = np.float64
        self._k1 = np.asarray(params.k1, dtype=f)
        self._k2 = np.asarray(params.k2, dtype=f)
        self._mu = np.asarray(params.mu, dtype=f)
        self._mu_dt = self._mu * dt_s
        self._rho_phi_dt = np.asarray(params.rho_phi, dtype=f) * dt_s
        self._rho_psi_dt = np.asarray(params.rho_psi, dtype=f) * dt_s
        self._decay_phi = 1.0 - dt_s * np.asarray(params.sigma_phi, dtype=f)
        self._decay_psi = 1.0 - dt_s * np.asarray(params.sigma_psi, dtype=f)
        self._D_hat = np.asarray(params.D_hat, dtype=f)
        self._p = 2.0 * params.l - 1.0
        self._k1p = self._k1 * self._p
        self._eps = np.full(n, params.eps)  # an array: np.maximum is slower with a scalar
        self._p_minus_1 = self._p - 1.0
        self._unit_D = bool(np.all(self._D_hat == 1.0))  # D̂ = I: D̂ v is v itself
        self._phi_bound = params.phi_bound
        self._bounded = params.phi_bound != np.inf
        self._tanh = params.sign_mode == "tanh"
        self._inv_bl = 1.0 / params.boundary_layer
        self._anti_windup = params.anti_windup
        self._l1, self._l2 = params.l1, params.l2
        self._higher_powers = params.l1 > 1 or params.l2 > 1  # γ rows beyond ξ1, ξ2
        self.tau = rows[6]  # = self.limiter.last_Nm
        self.z = rows[7]
        self.gamma = rows[8 : 8 + m]
        self.gamma[0] = 1.0
        self._xi1_buf = self.gamma[1] if params.l1 >= 1 else np.zeros(n)
        self._xi2_buf = self.gamma[1 + params.l1] if params.l2 >= 1 else np.zeros(n)
        self.xi1 = self._xi1_buf
        self.xi2 = self._xi2_buf
        self._est = rows[8 + m : 10 + 2 * m]  # [φ̂; ψ̂; xi1_offset]
        self._phi = self._est[:m]
        self.phi_hat = self._phi.T
        self.psi_hat = self._est[m]
        self.xi1_offset = self._est[m + 1]
        self._est_adapt = self._est[: m + 1]  # φ̂ and ψ̂ (cleared on reset)
        self._est_in = rows[10 + 2 * m :]  # [Δt ρφ z γ; Δt ρψ |z|; Δt μ e]
        self._est_in_phi = self._est_in[:m]
        self._abs_z = self._est_in[m]
        self._mu_dt_e = self._est_in[m + 1]
        self._est_both = rows[8 + m :]  # [states; increments]
        ones = np.ones((1, n))
        self._est_factor = np.vstack(
            [
                np.tile(self._decay_phi, (m, 1)),
                self._decay_psi[None, :],
                ones,  # ∫e: no leakage
                np.tile(self._rho_phi_dt, (m, 1)),
                self._rho_psi_dt[None, :],
                ones,  # Δt μ e is scaled when computed
            ]
        )
        # outputs / scratch
        self.theta_d = self._traj.q
        self.theta_r = self.reference.theta_r
        self.e = np.zeros(n)
        self.e_dot = np.zeros(n)
        self.tau_hat = np.zeros(n)
        self._a = np.zeros(n)
        self._b = np.zeros(n)
        self._v = np.zeros(n)
        self._tmp = np.zeros((m, n))
        self._z_rep = np.zeros((m, n))  # z in every row: γ z without a broadcasting multiply

    @property
    def params_name(self) -> str:
        """Name of the parameter set."""
        return self.params.name

    def reset(
        self,
        t_s: float,
        q_rad: FloatArray,
        dq_rad_per_s: FloatArray,
        tau_prev_Nm: FloatArray | None = None,
        *,
        align_reference: bool = True,
    ) -> None:
        """(Re)start at time ``t_s`` on a robot at ``q, dq`` applying ``tau_prev``.

        With ``align_reference`` the reference model starts at the robot (δ = q − θd,
        δ̇ = dq − θ̇d), so e = ė = ξ1 = ξ2 = z = 0 and the first command is ≈ 0; the
        reference then relaxes back onto θd through the impedance dynamics. Integrators and
        estimates are cleared, and the rate limiter starts from ``tau_prev``: restarting on
        a moving robot gives no torque jump beyond the rate limit.
        """
        traj = self._traj
        traj.evaluate(t_s)
        if align_reference:
            self.reference.reset(q_rad - traj.q, dq_rad_per_s - traj.dq)
        else:
            self.reference.reset()
        # ξ1(t0) = 0: offset = −e(t0)
        self.xi1_offset[:] = q_rad - traj.q - self.reference.delta
        self._est_adapt[:] = 0.0
        self.limiter.reset(tau_prev_Nm)  # self.tau is its last_Nm

    def compute(
        self, t_s: float, q_rad: FloatArray, dq_rad_per_s: FloatArray, tau_ext_Nm: FloatArray
    ) -> FloatArray:
        """One control tick at time ``t_s``; returns the torque command (owned buffer)."""
        traj = self._traj
        traj.evaluate(t_s)
        ref = self.reference
        ref.update(traj.out, tau_ext_Nm)
        e, xi1, xi2, z = self.e, self._xi1_buf, self._xi2_buf, self.z
        # e = θr − θ ;  ė = θ̇r − θ̇ ;  ξ2 = ė + μ e ;  ξ1 = e + (μ∫e − e0)
        np.subtract(ref.theta_r, q_rad, out=e)
        np.subtract(ref.theta_r_dot, dq_rad_per_s, out=self.e_dot)
        np.multiply(self._mu, e, out=xi2)
        xi2 += self.e_dot
        np.add(e, self.xi1_offset, out=xi1)
        # a = |ξ1|_ε^(p−1);  sig^p(ξ1) = ξ1 a;  z = ξ2 + k1 ξ1 a
        a = self._a
        np.abs(xi1, out=a)
        np.maximum(a, self._eps, out=a)
        a **= self._p_minus_1
        np.multiply(xi1, a, out=z)
        z *= self._k1
        z += xi2
        g = self.gamma
        if self._higher_powers:
            for k in range(2, self._l1 + 1):
                np.multiply(g[k - 1], xi1, out=g[k])
            for k in range(2, self._l2 + 1):
                row = self._l1 + k
                np.multiply(g[row - 1], xi2, out=g[row])
        # τ̂ = γ·φ̂ (Eqs. 7-8)
        tmp = self._tmp
        np.multiply(g, self._phi, out=tmp)
        np.add.reduce(tmp, axis=0, out=self.tau_hat)
        # v = ξ1 + k1 p a ξ2 + k2 sig^p(z) + τ̂ + ψ̂ sgn(z)  (Eq. 6)
        v, b, abs_z = self._v, self._b, self._abs_z
        np.multiply(self._k1p, a, out=v)
        v *= xi2
        v += xi1
        v += self.tau_hat
        np.abs(z, out=abs_z)
        np.maximum(abs_z, self._eps, out=b)
        b **= self._p_minus_1
        b *= z
        b *= self._k2
        v += b
        if self._tanh:
            np.multiply(z, self._inv_bl, out=b)
            np.tanh(b, out=b)
        else:
            np.sign(z, out=b)
        b *= self.psi_hat
        v += b
        # τ = limit(D̂ v), into self.tau (the limiter's last output)
        if not self._unit_D:
            v *= self._D_hat
        tau = self.limiter.limit(v)
        # adaptation, Eqs. 9-10 (explicit Euler with leakage), and μ∫e, frozen on saturated
        # joints (anti-windup), in one update of the rows [φ̂; ψ̂; μ∫e − e0]:
        #   states ← [1 − Δt σφ; 1 − Δt σψ; 1] states + [Δt ρφ; Δt ρψ; 1] [z γ; |z|; Δt μ e]
        # ψ̂ stays >= 0 by construction (0 < decay < 1 and |z| >= 0): no clamp needed.
        z_rep = self._z_rep
        z_rep[...] = z
        np.multiply(g, z_rep, out=self._est_in_phi)
        mu_dt_e = self._mu_dt_e
        np.multiply(self._mu_dt, e, out=mu_dt_e)
        if self._anti_windup and self.limiter.any_limited:
            mu_dt_e[self.limiter.limited] = 0.0
        est_both = self._est_both
        est_both *= self._est_factor
        self._est += self._est_in
        if self._bounded:
            np.clip(self._phi, -self._phi_bound, self._phi_bound, out=self._phi)
        ref.advance(self.dt_s)
        return tau

    def lyapunov(self, phi_true: FloatArray | None = None, psi_true: FloatArray | None = None) -> FloatArray:
        """V_i of Eq. 11 per joint at the last tick, for true φ (dof, n_terms) and ψ (dof,)."""
        n, m = self.phi_hat.shape
        phi = np.zeros((n, m)) if phi_true is None else phi_true
        psi = np.zeros(n) if psi_true is None else psi_true
        phi_t = phi - self.phi_hat
        psi_t = psi - self.psi_hat
        rho_phi = np.asarray(self.params.rho_phi)
        rho_psi = np.asarray(self.params.rho_psi)
        out: FloatArray = 0.5 * self.xi1**2 + 0.5 * self.z**2
        out = out + 0.5 * ((phi_t**2).sum(axis=1) / rho_phi + psi_t**2 / rho_psi)
        return out
