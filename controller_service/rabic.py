"""Robust Adaptive Backstepping Impedance Control (RABIC), Eqs. 4-10, vectorised over joints.

One tick (:meth:`RabicController.compute`), in the order of RABIC_NOTES.md's discrete
algorithm, all joints at once; each step is a method named after what it computes:

====  ===========================  ==========================================================
step  paper                        computes
====  ===========================  ==========================================================
1     Eq. 4, reference model       θr = θd + δ,  δ̈ = (τd − τext − Br δ̇ − Kr δ) / Mr
2     Sec. 2, error variables      e = θr − θ,  ξ2 = ė + μ e,  ξ1 = ∫ξ2 = e − e0 + μ ∫e
3     Sec. 3, backstepping         z = ξ2 + k1 sig^(2l−1)(ξ1)
4     Eqs. 7-8, Taylor estimator   γ = [1, ξ1..ξ1^l1, ξ2..ξ2^l2],  τ̂ = γ·φ̂
5     Eq. 6, control law           v = ξ1 + k1 (2l−1) |ξ1|_ε^(2l−2) ξ2 + k2 sig^(2l−1)(z)
                                       + τ̂ + ψ̂ sign(z),  τ = limit(D̂ v)
6     Eqs. 9-10, adaptive laws     φ̂ += Δt (ρφ z γ − σφ φ̂),  ψ̂ += Δt (ρψ |z| − σψ ψ̂)
      (and the integrator)         ∫e += Δt e; on a clipped joint, by ``anti_windup``:
                                   φ̂, ψ̂ and ∫e held while they would push further
                                   past the limit (``"conditional"``), ∫e held
                                   (``"integrator"``) or nothing held (``"none"``)
7     Eq. 4, integration           δ̇ += Δt δ̈,  δ += Δt δ̇  (semi-implicit Euler)
====  ===========================  ==========================================================

Corrections of RABIC_NOTES.md: ``|ξ1|^(2(l−1))`` (even, regularised: ``|x|_ε = max(|x|, ε)``),
``l ∈ (½, 1)``, signed powers ``sig^p(x) = sign(x)|x|^p`` (Remark 1), ``ξ20 = 0`` (so the
regressor's ``∫(ξ2 − ξ20)`` is ξ1 itself). The signed powers are computed as
``sig^p(x) = x · |x|_ε^(p−1)``: identical for |x| ≥ ε and linear (no infinite slope) inside ±ε.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller_service.impedance import ReferenceModel
from controller_service.limits import limiter_for
from controller_service.params import RabicParams
from controller_service.trajectories import SineTrajectory

FloatArray = NDArray[np.float64]


class _Layout:
    """Where each signal lives in the controller's one array of rows (each of length dof).

    ========================  =======================================================
    rows                      signal
    ========================  =======================================================
    ``DESIRED`` (3)           θd, θ̇d, θ̈d (the trajectory evaluator writes them)
    ``REFERENCE`` (3)         θr, θ̇r, θ̈r (the reference model writes them)
    ``TAU``                   τ (the limiter's output)
    ``Z``                     z
    ``GAMMA`` (m)             γ = [1, ξ1..ξ1^l1, ξ2..ξ2^l2]: ξ1 and ξ2 live in their γ rows
    ``STATES`` (m + 2)        φ̂ (m rows, term-major), ψ̂, ``xi1_offset`` = μ∫e − e0
    ``INCREMENTS`` (m + 2)    Δt ρφ z γ (m rows), Δt ρψ |z|, Δt μ e
    ========================  =======================================================

    ``STATES`` and ``INCREMENTS`` are adjacent, so Eqs. 9-10 and the integrator are one
    multiply of [states; increments] by [1 − Δt σ; Δt ρ] and one add (step 6). A logger
    copies every output with one slice assignment.
    """

    DESIRED = slice(0, 3)
    REFERENCE = slice(3, 6)
    TAU = 6
    Z = 7

    def __init__(self, n_terms: int) -> None:
        m = n_terms
        self.n_rows = 12 + 3 * m
        self.GAMMA = slice(8, 8 + m)
        self.STATES = slice(8 + m, 10 + 2 * m)
        self.INCREMENTS = slice(10 + 2 * m, 12 + 3 * m)
        self.STATES_AND_INCREMENTS = slice(8 + m, 12 + 3 * m)


class RabicController:
    """RABIC for n joints. Owns its state and output buffers (overwritten each tick).

    Attributes (all shape (dof,) unless stated, valid after :meth:`compute`):
        theta_d, theta_r: desired and reference positions [rad].
        e, e_dot: θr − θ [rad], θ̇r − θ̇ [rad/s].  xi1, xi2, z: the backstepping variables.
        gamma: regressor γ, shape (n_terms, dof).  tau_hat: γ·φ̂ [N m].
        phi_hat: Taylor coefficients φ̂, shape (dof, n_terms) (a transposed view).
        psi_hat: ψ̂, the robust bound estimate.
        xi1_offset: μ∫e − e0, so that ξ1 = e + xi1_offset.
        tau: the limited torque command [N m] (the limiter's memory of its last output too:
            read, do not modify).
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
        lay = _Layout(m)
        self._rows = rows = np.zeros((lay.n_rows, n))
        self._traj = trajectory.evaluator(out=rows[lay.DESIRED])
        self.reference = ReferenceModel(params.impedance, ref=rows[lay.REFERENCE])
        self.limiter = limiter_for(params.limits, dt_s, last_Nm=rows[lay.TAU])
        self._gains(params, dt_s)
        # named views of the rows
        self.theta_d = self._traj.q
        self.theta_r = self.reference.theta_r
        self.tau = rows[lay.TAU]  # = self.limiter.last_Nm
        self.z = rows[lay.Z]
        self.gamma = rows[lay.GAMMA]
        self.gamma[0] = 1.0
        self.xi1 = self.gamma[1] if params.l1 >= 1 else np.zeros(n)
        self.xi2 = self.gamma[1 + params.l1] if params.l2 >= 1 else np.zeros(n)
        states, increments = rows[lay.STATES], rows[lay.INCREMENTS]
        self._states, self._increments = states, increments
        self._states_and_increments = rows[lay.STATES_AND_INCREMENTS]
        self._phi = states[:m]  # φ̂, term-major (m, dof)
        self.phi_hat = self._phi.T
        self.psi_hat = states[m]
        self.xi1_offset = states[m + 1]
        self._adaptive = states[: m + 1]  # φ̂ and ψ̂ (cleared on reset)
        self._n_adaptive = m + 1  # increment rows of φ̂ and ψ̂ (the anti-windup drops them)
        self._z_gamma = increments[:m]  # z γ, scaled by Δt ρφ in step 6
        self._abs_z = increments[m]  # |z|, scaled by Δt ρψ in step 6
        self._mu_e_dt = increments[m + 1]
        # [1 − Δt σφ (m rows); 1 − Δt σψ; 1 (∫e: no leakage); Δt ρφ (m rows); Δt ρψ; 1 (Δt μ e
        # is scaled when computed)]
        ones = np.ones((1, n))
        self._update_factor = np.vstack(
            [
                np.tile(1.0 - dt_s * self._sigma_phi, (m, 1)),
                (1.0 - dt_s * self._sigma_psi)[None, :],
                ones,
                np.tile(dt_s * self._rho_phi, (m, 1)),
                (dt_s * self._rho_psi)[None, :],
                ones,
            ]
        )
        # other outputs and scratch
        self.e = np.zeros(n)
        self.e_dot = np.zeros(n)
        self.tau_hat = np.zeros(n)
        self._xi1_pow = np.zeros(n)  # |ξ1|_ε^(p−1): sig^p(ξ1) = ξ1 · this (steps 3 and 5)
        self._v = np.zeros(n)
        self._scratch = np.zeros(n)
        self._gamma_phi = np.zeros((m, n))
        self._z_rows = np.zeros((m, n))  # z in every row: γ z without a broadcasting multiply

    def _gains(self, params: RabicParams, dt_s: float) -> None:
        """The gains as arrays, and the constants derived from them."""
        f = np.float64
        n = params.dof
        self._k1 = np.asarray(params.k1, dtype=f)
        self._k2 = np.asarray(params.k2, dtype=f)
        self._mu = np.asarray(params.mu, dtype=f)
        self._mu_dt = self._mu * dt_s
        self._rho_phi = np.asarray(params.rho_phi, dtype=f)
        self._rho_psi = np.asarray(params.rho_psi, dtype=f)
        self._sigma_phi = np.asarray(params.sigma_phi, dtype=f)
        self._sigma_psi = np.asarray(params.sigma_psi, dtype=f)
        self._D_hat = np.asarray(params.D_hat, dtype=f)
        self._unit_D = bool(np.all(self._D_hat == 1.0))  # D̂ = I: D̂ v is v itself
        self._p = 2.0 * params.l - 1.0  # the exponent 2l − 1 of the signed powers
        self._p_minus_1 = self._p - 1.0
        self._k1p = self._k1 * self._p
        self._eps = np.full(n, params.eps)  # an array: np.maximum is slower with a scalar
        self._phi_bound = params.phi_bound
        self._bounded = params.phi_bound != np.inf
        self._tanh = params.sign_mode == "tanh"
        self._inv_bl = 1.0 / params.boundary_layer
        self._anti_windup = params.anti_windup != "none"
        self._conditional = params.anti_windup == "conditional"
        self._l1, self._l2 = params.l1, params.l2
        self._higher_powers = params.l1 > 1 or params.l2 > 1  # γ rows beyond ξ1, ξ2

    @property
    def params_name(self) -> str:
        """Name of the parameter set."""
        return self.params.name

    def signals(self) -> dict[str, FloatArray]:
        """The live buffers of the controller's signals, by telemetry name (see
        :meth:`controller_service.base.Controller.signals`)."""
        return {
            "theta_d": self.theta_d,
            "theta_r": self.theta_r,
            "e": self.e,
            "tau": self.tau,
            "xi1": self.xi1,
            "xi2": self.xi2,
            "z": self.z,
            "phi_hat": self.phi_hat,
            "psi_hat": self.psi_hat,
        }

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
        self._adaptive[:] = 0.0
        self.limiter.reset(tau_prev_Nm)  # self.tau is its last_Nm

    def compute(
        self, t_s: float, q_rad: FloatArray, dq_rad_per_s: FloatArray, tau_ext_Nm: FloatArray
    ) -> FloatArray:
        """One control tick at time ``t_s``; returns the torque command (owned buffer)."""
        self._traj.evaluate(t_s)
        self.reference.update(self._traj.out, tau_ext_Nm)  # step 1
        self._errors(q_rad, dq_rad_per_s)  # step 2
        self._backstepping_variable()  # step 3
        self._taylor_estimate()  # step 4
        tau = self._control_law()  # step 5
        self._adapt()  # step 6
        self.reference.advance(self.dt_s)  # step 7
        return tau

    def _errors(self, q_rad: FloatArray, dq_rad_per_s: FloatArray) -> None:
        """Step 2 (Sec. 2): e = θr − θ, ė = θ̇r − θ̇, ξ2 = ė + μ e, ξ1 = e + (μ∫e − e0)."""
        ref, e = self.reference, self.e
        np.subtract(ref.theta_r, q_rad, out=e)
        np.subtract(ref.theta_r_dot, dq_rad_per_s, out=self.e_dot)
        np.multiply(self._mu, e, out=self.xi2)
        self.xi2 += self.e_dot
        np.add(e, self.xi1_offset, out=self.xi1)

    def _backstepping_variable(self) -> None:
        """Step 3: z = ξ2 + k1 sig^p(ξ1) with sig^p(ξ1) = ξ1 |ξ1|_ε^(p−1), p = 2l − 1."""
        xi1, z, pw = self.xi1, self.z, self._xi1_pow
        np.abs(xi1, out=pw)
        np.maximum(pw, self._eps, out=pw)
        pw **= self._p_minus_1
        np.multiply(xi1, pw, out=z)
        z *= self._k1
        z += self.xi2

    def _taylor_estimate(self) -> None:
        """Step 4, Eqs. 7-8: γ = [1, ξ1..ξ1^l1, ξ2..ξ2^l2] (with ξ20 = 0), τ̂ = γ·φ̂."""
        g = self.gamma
        if self._higher_powers:
            for k in range(2, self._l1 + 1):
                np.multiply(g[k - 1], self.xi1, out=g[k])
            for k in range(2, self._l2 + 1):
                row = self._l1 + k
                np.multiply(g[row - 1], self.xi2, out=g[row])
        np.multiply(g, self._phi, out=self._gamma_phi)
        np.add.reduce(self._gamma_phi, axis=0, out=self.tau_hat)

    def _control_law(self) -> FloatArray:
        """Step 5, Eq. 6: v = ξ1 + k1 p |ξ1|_ε^(p−1) ξ2 + k2 sig^p(z) + τ̂ + ψ̂ sign(z),
        τ = limit(D̂ v) (into :attr:`tau`, the limiter's last output).

        ``p − 1 = 2(l − 1)``: the first power is the corrected ``|ξ1|^(2(l−1))``.
        """
        z, v, s = self.z, self._v, self._scratch
        np.multiply(self._k1p, self._xi1_pow, out=v)
        v *= self.xi2
        v += self.xi1
        v += self.tau_hat
        # k2 sig^p(z) = k2 z |z|_ε^(p−1); |z| is kept for ψ̂'s update (step 6)
        np.abs(z, out=self._abs_z)
        np.maximum(self._abs_z, self._eps, out=s)
        s **= self._p_minus_1
        s *= z
        s *= self._k2
        v += s
        if self._tanh:  # the boundary-layer option: tanh(z / ϵ) for sign(z)
            np.multiply(z, self._inv_bl, out=s)
            np.tanh(s, out=s)
        else:
            np.sign(z, out=s)
        s *= self.psi_hat
        v += s
        if not self._unit_D:
            v *= self._D_hat
        return self.limiter.limit(v)

    def _adapt(self) -> None:
        """Step 6, Eqs. 9-10 (explicit Euler with leakage) and the integrator ∫e, in one
        update of the rows [φ̂; ψ̂; μ∫e − e0]::

            states ← [1 − Δt σφ; 1 − Δt σψ; 1] states + [Δt ρφ; Δt ρψ; 1] [z γ; |z|; Δt μ e]

        On joints the limiter clipped this tick (anti-windup, see
        :attr:`~controller_service.params.RabicParams.anti_windup`): ``"conditional"`` drops
        the increments of φ̂ and ψ̂ where ``(v − τ) z > 0`` and that of ∫e where
        ``(v − τ) e > 0`` (v: the unclipped command, τ: the limited one), so an estimate
        stops where its growth would push the command further past the limit and leakage
        alone acts; ``"integrator"`` drops ∫e's increment on every clipped joint. ψ̂ stays
        >= 0 by construction (0 < 1 − Δt σψ < 1 and |z| >= 0): no clamp needed. With a
        finite ``phi_bound``, φ̂ is clamped elementwise to ±bound.
        """
        z_rows = self._z_rows
        z_rows[...] = self.z
        np.multiply(self.gamma, z_rows, out=self._z_gamma)
        mu_e_dt = self._mu_e_dt
        np.multiply(self._mu_dt, self.e, out=mu_e_dt)
        if self._anti_windup and self.limiter.any_limited:  # rare: only while clipping
            clipped = self.limiter.limited
            if self._conditional:
                # a few joints, one or two clipped: a Python loop is several times cheaper
                # than boolean-mask numpy calls here
                v, tau, z, e = self._v.tolist(), self.tau.tolist(), self.z.tolist(), self.e.tolist()
                inc, na = self._increments, self._n_adaptive
                for i, c in enumerate(clipped.tolist()):
                    if c:
                        past = v[i] - tau[i]  # > 0: clipped from above (the law asked for more)
                        if past * z[i] > 0.0:
                            inc[:na, i] = 0.0
                        if past * e[i] > 0.0:
                            mu_e_dt[i] = 0.0
            else:
                mu_e_dt[clipped] = 0.0
        self._states_and_increments *= self._update_factor
        self._states += self._increments
        if self._bounded:
            np.clip(self._phi, -self._phi_bound, self._phi_bound, out=self._phi)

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
