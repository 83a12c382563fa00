"""Robust Adaptive Backstepping Impedance Control (RABIC), Eqs. 4-10, joint by joint.

One tick (:meth:`RabicController.compute`), in the order of RABIC_NOTES.md's discrete
algorithm, for each joint in turn, in Python floats on one array of rows (numpy views of it
for everyone who reads the signals). Why not numpy: on 7-9 joints a numpy call costs its
overhead, not its arithmetic, and the tick takes ~40 of them; the same steps in floats take
about half the time, and less again in the 1 kHz loop, where each step runs on cold caches
after ~1 ms of Zenoh and kernel work (``rabic bench controller``; README, "The loop"):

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

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from controller_service.impedance import ReferenceModel
from controller_service.limits import limiter_for
from controller_service.params import RabicParams
from controller_service.trajectories import SineTrajectory

FloatArray = NDArray[np.float64]

MAX_PERIODS_PER_TICK = 10
"""The most periods one tick integrates over: a state ``k`` periods after the last one (the
robot skipped ticks, or the controller answered only the newest of several queued states)
advances δ, ∫e, φ̂ and ψ̂ over ``k`` periods, as libfranka hands its callback the elapsed
period; a longer gap (the robot's reflex is 20 periods) counts as 10 so that Euler stays
well inside its stability bound (the stiffest reference model here, Br = 35 s⁻¹, is stable up
to ~57 ms per step)."""


class _Layout:
    """Where each signal lives in the controller's one array of rows (each of length dof).

    ========================  =======================================================
    rows                      signal
    ========================  =======================================================
    ``DESIRED`` (3)           θd, θ̇d, θ̈d (the trajectory evaluator writes them)
    ``REFERENCE`` (3)         θr, θ̇r, θ̈r
    ``TAU``                   τ (the limiter's memory of its last output)
    ``Z``                     z
    ``GAMMA`` (m)             γ = [1, ξ1..ξ1^l1, ξ2..ξ2^l2]: ξ1 and ξ2 live in their γ rows
    ``STATES`` (m + 2)        φ̂ (m rows, term-major), ψ̂, ``xi1_offset`` = μ∫e − e0
    ``DELTA`` (3)             δ, δ̇, δ̈ of the reference model (its ``state``)
    ``E``, ``E_DOT``          e, ė
    ``TAU_HAT``               τ̂ = γ·φ̂
    ``XI1``, ``XI2``          ξ1, ξ2 where γ has no row for them (l1 = 0, l2 = 0)
    ========================  =======================================================

    A logger copies every output with one slice assignment.
    """

    DESIRED = slice(0, 3)
    REFERENCE = slice(3, 6)
    TAU = 6
    Z = 7

    def __init__(self, n_terms: int) -> None:
        m = n_terms
        self.n_rows = 18 + 2 * m
        self.GAMMA = slice(8, 8 + m)
        self.STATES = slice(8 + m, 10 + 2 * m)
        self.DELTA = slice(10 + 2 * m, 13 + 2 * m)
        self.E = 13 + 2 * m
        self.E_DOT = 14 + 2 * m
        self.TAU_HAT = 15 + 2 * m
        self.XI1 = 16 + 2 * m
        self.XI2 = 17 + 2 * m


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
        # the same memory as Python floats, flat (row r, joint i at r·n + i): what compute() uses
        self._flat = rows.data.cast("B").cast("d")
        self._traj = trajectory.evaluator(out=rows[lay.DESIRED])
        self.reference = ReferenceModel(params.impedance, ref=rows[lay.REFERENCE], state=rows[lay.DELTA])
        self.limiter = limiter_for(params.limits, dt_s, last_Nm=rows[lay.TAU])
        # named views of the rows
        self.theta_d = self._traj.q
        self.theta_r = self.reference.theta_r
        self.tau: FloatArray = rows[lay.TAU]  # = self.limiter.last_Nm
        self.z = rows[lay.Z]
        self.gamma = rows[lay.GAMMA]
        self.gamma[0] = 1.0
        g0 = lay.GAMMA.start
        xi1_row = g0 + 1 if params.l1 >= 1 else lay.XI1
        xi2_row = g0 + 1 + params.l1 if params.l2 >= 1 else lay.XI2
        self.xi1 = rows[xi1_row]
        self.xi2 = rows[xi2_row]
        states = rows[lay.STATES]
        self._phi = states[:m]  # φ̂, term-major (m, dof)
        self.phi_hat = self._phi.T
        self.psi_hat = states[m]
        self.xi1_offset = states[m + 1]
        self._adaptive = states[: m + 1]  # φ̂ and ψ̂ (cleared on reset)
        self.e = rows[lay.E]
        self.e_dot = rows[lay.E_DOT]
        self.tau_hat = rows[lay.TAU_HAT]
        s0 = lay.STATES.start
        # offsets into _flat of row 0 of each signal (+ joint index): see compute()
        self._at = (
            lay.REFERENCE.start * n,
            lay.TAU * n,
            lay.Z * n,
            (g0 + 1) * n,  # γ's rows after the constant 1
            s0 * n,  # φ̂
            (s0 + m) * n,  # ψ̂
            (s0 + m + 1) * n,  # μ∫e − e0
            lay.DELTA.start * n,
            lay.E * n,
            lay.E_DOT * n,
            lay.TAU_HAT * n,
            xi1_row * n,
            xi2_row * n,
        )
        self._limited = [False] * n
        self._t_last = 0.0
        self._gains(params, dt_s)

    def _gains(self, params: RabicParams, dt_s: float) -> None:
        """The gains per joint as Python floats, and the flags that pick compute()'s branches."""
        self._p = 2.0 * params.l - 1.0  # the exponent 2l − 1 of the signed powers
        self._p_minus_1 = self._p - 1.0
        self._eps = float(params.eps)
        self._phi_bound = float(params.phi_bound)
        self._bounded = params.phi_bound != math.inf
        self._tanh = params.sign_mode == "tanh"
        self._inv_bl = 1.0 / params.boundary_layer
        self._anti_windup = params.anti_windup != "none"
        self._conditional = params.anti_windup == "conditional"
        self._l1, self._l2 = params.l1, params.l2
        self._first_order = params.l1 == 1 and params.l2 == 1  # γ = [1, ξ1, ξ2]: no loops
        coefficients = self.reference.joint_coefficients()
        self._unit_Mr = all(c[2] == 1.0 for c in coefficients)  # Mr = I: τext/Mr is τext itself
        self._any_tau_d = any(c[3] != 0.0 for c in coefficients)
        self._unit_D = all(d == 1.0 for d in params.D_hat)  # D̂ = I: D̂ v is v itself
        self._coefficients = coefficients
        self._joints = self._joint_table(dt_s)
        self._tables = {1: self._joints}  # by periods per tick (MAX_PERIODS_PER_TICK)

    def _joint_table(self, dt_s: float) -> list[tuple[float, ...]]:
        """Per joint, for ticks of ``dt_s``: k1, k2, μ, k1 (2l − 1), Δt μ, 1 − Δt σφ, Δt ρφ,
        1 − Δt σψ, Δt ρψ, D̂, −Kr/Mr, −Br/Mr, 1/Mr, τd/Mr, τmax, rate·Δt (the limiter's step:
        always one period, the robot's own rule)."""
        params, p = self.params, self._p
        return [
            (k1, k2, mu, k1 * p, mu * dt_s, 1.0 - dt_s * sp, dt_s * rp, 1.0 - dt_s * ss, dt_s * rs, *rest)
            for k1, k2, mu, sp, rp, ss, rs, *rest in zip(
                params.k1,
                params.k2,
                params.mu,
                params.sigma_phi,
                params.rho_phi,
                params.sigma_psi,
                params.rho_psi,
                params.D_hat,
                *zip(*self._coefficients, strict=True),
                *zip(*self.limiter.joint_limits(), strict=True),
                strict=True,
            )
        ]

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
        self._t_last = t_s

    def compute(
        self, t_s: float, q_rad: FloatArray, dq_rad_per_s: FloatArray, tau_ext_Nm: FloatArray
    ) -> FloatArray:
        """One control tick at time ``t_s``; returns the torque command (owned buffer).

        Steps 1-7 of the module's table for each joint: every value is a Python float read
        from and written to :attr:`_flat`, the rows' memory. A tick ``k`` >= 2 periods after
        the last one integrates over ``k`` periods (at most :data:`MAX_PERIODS_PER_TICK`).
        """
        self._traj.evaluate(t_s)  # θd, θ̇d, θ̈d into the rows
        dt, joints = self.dt_s, self._joints
        elapsed = t_s - self._t_last
        self._t_last = t_s
        if elapsed > 1.5 * dt:
            dt, joints = self._catch_up(elapsed)
        f = self._flat
        n = self.dof
        q, dq, tau_ext = q_rad.tolist(), dq_rad_per_s.tolist(), tau_ext_Nm.tolist()
        a_ref, a_tau, a_z, a_gam, a_phi, a_psi, a_off, a_delta, a_e, a_edot, a_that, a_xi1, a_xi2 = self._at
        eps, pm1 = self._eps, self._p_minus_1
        unit_mr, any_tau_d, unit_d = self._unit_Mr, self._any_tau_d, self._unit_D
        first_order, tanh, inv_bl = self._first_order, self._tanh, self._inv_bl
        anti_windup, conditional, bounded = self._anti_windup, self._conditional, self._bounded
        m = self._l1 + self._l2  # γ's terms after the constant 1
        limited = self._limited
        any_limited = False
        for i, (
            k1,
            k2,
            mu,
            k1p,
            mu_dt,
            f_phi,
            r_phi,
            f_psi,
            r_psi,
            d_hat,
            nk,
            nb,
            inv_m,
            td,
            tmax,
            step,
        ) in enumerate(joints):
            # step 1, Eq. 4: δ̈ = −Kr/Mr δ − Br/Mr δ̇ − τext/Mr + τd/Mr; θr = θd + δ
            d, dd = f[a_delta + i], f[a_delta + n + i]
            ddd = nk * d + nb * dd
            ddd = ddd - tau_ext[i] if unit_mr else ddd - tau_ext[i] * inv_m
            if any_tau_d:
                ddd += td
            th_r, th_r_dot = f[i] + d, f[n + i] + dd
            f[a_ref + i], f[a_ref + n + i], f[a_ref + 2 * n + i] = th_r, th_r_dot, f[2 * n + i] + ddd
            f[a_delta + 2 * n + i] = ddd
            # step 2: e = θr − θ, ξ2 = ė + μ e, ξ1 = e + (μ∫e − e0)
            e = th_r - q[i]
            e_dot = th_r_dot - dq[i]
            xi2 = mu * e + e_dot
            xi1 = e + f[a_off + i]
            # step 3: z = ξ2 + k1 sig^p(ξ1), sig^p(x) = x |x|_ε^(p−1)
            ab = xi1 if xi1 >= 0.0 else -xi1
            pw = (ab if ab > eps else eps) ** pm1
            z = xi1 * pw * k1 + xi2
            # step 4, Eqs. 7-8: γ = [1, ξ1..ξ1^l1, ξ2..ξ2^l2], τ̂ = γ·φ̂
            gam: Sequence[float]
            if first_order:
                gam = (xi1, xi2)
                phi0, phi1, phi2 = f[a_phi + i], f[a_phi + n + i], f[a_phi + 2 * n + i]
                tau_hat = phi0 + xi1 * phi1 + xi2 * phi2
            else:
                gam = self._powers(xi1, xi2)
                tau_hat = f[a_phi + i]
                for k in range(m):
                    tau_hat += gam[k] * f[a_phi + (k + 1) * n + i]
                    f[a_gam + k * n + i] = gam[k]
            # step 5, Eq. 6: v = ξ1 + k1 p |ξ1|_ε^(p−1) ξ2 + k2 sig^p(z) + τ̂ + ψ̂ sign(z)
            v = k1p * pw * xi2 + xi1 + tau_hat
            abs_z = z if z >= 0.0 else -z
            v += (abs_z if abs_z > eps else eps) ** pm1 * z * k2
            psi = f[a_psi + i]
            if tanh:  # the boundary-layer option: tanh(z / ϵ) for sign(z)
                v += math.tanh(z * inv_bl) * psi
            elif z > 0.0:
                v += psi
            elif z < 0.0:
                v -= psi
            if not unit_d:
                v *= d_hat
            # τ = limit(D̂ v): ±τmax and rate·Δt around the last output (the limiter's rule)
            last = f[a_tau + i]
            lo, hi = last - step, last + step
            tau = v if v > lo else lo
            if tau < -tmax:
                tau = -tmax
            if tau > hi:
                tau = hi
            if tau > tmax:
                tau = tmax
            f[a_tau + i] = tau
            clipped = tau != v
            limited[i] = clipped
            # step 6, Eqs. 9-10: φ̂ += Δt (ρφ z γ − σφ φ̂), ψ̂ += Δt (ρψ |z| − σψ ψ̂), ∫e += Δt e;
            # on a clipped joint, by ``anti_windup``: "conditional" drops the increments of φ̂
            # and ψ̂ where (v − τ) z > 0 and that of ∫e where (v − τ) e > 0 (they would push the
            # command further past the limit; leakage still acts), "integrator" drops ∫e's
            adapt = integrate = True
            if clipped:
                any_limited = True
                if anti_windup:
                    past = v - tau  # > 0: clipped from above (the law asked for more)
                    adapt = not conditional or past * z <= 0.0
                    integrate = conditional and past * e <= 0.0
            if first_order:
                if adapt:
                    phi0 = phi0 * f_phi + z * r_phi
                    phi1 = phi1 * f_phi + xi1 * z * r_phi
                    phi2 = phi2 * f_phi + xi2 * z * r_phi
                else:
                    phi0, phi1, phi2 = phi0 * f_phi, phi1 * f_phi, phi2 * f_phi
                if bounded:
                    phi0, phi1, phi2 = self._clamp(phi0), self._clamp(phi1), self._clamp(phi2)
                f[a_phi + i], f[a_phi + n + i], f[a_phi + 2 * n + i] = phi0, phi1, phi2
            else:
                self._adapt_terms(i, gam, z if adapt else 0.0, f_phi, r_phi)
            f[a_psi + i] = psi * f_psi + abs_z * r_psi if adapt else psi * f_psi
            if integrate:
                f[a_off + i] += mu_dt * e
            # step 7, Eq. 4: semi-implicit Euler, δ̇ first, then δ with the new δ̇
            dd += dt * ddd
            f[a_delta + i] = d + dt * dd
            f[a_delta + n + i] = dd
            f[a_e + i], f[a_edot + i], f[a_xi1 + i], f[a_xi2 + i] = e, e_dot, xi1, xi2
            f[a_z + i], f[a_that + i] = z, tau_hat
        self.limiter.record_limited(limited, any_limited)
        return self.tau

    def _catch_up(self, elapsed_s: float) -> tuple[float, list[tuple[float, ...]]]:
        """The tick's Δt and joint table when ``elapsed_s`` spans several periods."""
        k = min(round(elapsed_s / self.dt_s), MAX_PERIODS_PER_TICK)
        table = self._tables.get(k)
        if table is None:
            table = self._tables[k] = self._joint_table(k * self.dt_s)
        return k * self.dt_s, table

    def _powers(self, xi1: float, xi2: float) -> list[float]:
        """γ after its constant 1: ξ1, ξ1², …, ξ1^l1, ξ2, …, ξ2^l2 (each power the previous
        one times the base)."""
        out: list[float] = []
        for base, order in ((xi1, self._l1), (xi2, self._l2)):
            g = base
            for k in range(order):
                if k:
                    g *= base
                out.append(g)
        return out

    def _adapt_terms(self, i: int, gam: Sequence[float], z: float, f_phi: float, r_phi: float) -> None:
        """Eq. 9 on joint ``i`` for any Taylor order: φ̂_k ← (1 − Δt σφ) φ̂_k + Δt ρφ z γ_k
        (``z`` = 0: leakage only, the anti-windup's hold), clamped to ±``phi_bound``."""
        f, n = self._flat, self.dof
        at = self._at[4] + i
        for k, g in enumerate((1.0, *gam)):
            x = f[at + k * n] * f_phi + g * z * r_phi
            f[at + k * n] = self._clamp(x) if self._bounded else x

    def _clamp(self, x: float) -> float:
        """``x`` within ±``phi_bound``."""
        b = self._phi_bound
        return b if x > b else (-b if x < -b else x)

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
