"""The reference impedance model (Eq. 4).

With δ = θr − θd:  Mr δ̈ + Br δ̇ + Kr δ = τd − Jᵀfe, per joint (diagonal). The model is
driven by the measured external joint torque ``tau_ext`` (robot-on-environment positive,
the sign of libfranka's ``tau_ext_hat_filtered``), so contact moves θr away from the
obstacle. Integrated with semi-implicit Euler at the control period.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller_service.params import ImpedanceParams

FloatArray = NDArray[np.float64]


class ReferenceModel:
    """Per-joint reference impedance model producing θr, θ̇r, θ̈r.

    Buffers are owned by the model (:attr:`ref` may be given) and overwritten by
    :meth:`update`; copy to keep.

    Attributes:
        state: rows δ = θr − θd [rad], δ̇ [rad/s], δ̈ [rad/s^2], shape (3, dof).
        ref: rows θr, θ̇r, θ̈r of the last update, shape (3, dof).
        delta, delta_dot, delta_ddot, theta_r, theta_r_dot, theta_r_ddot: row views.
    """

    def __init__(
        self, params: ImpedanceParams, ref: FloatArray | None = None, state: FloatArray | None = None
    ) -> None:
        """Set up the model; ``ref``, ``state``: arrays of shape (3, dof) to keep :attr:`ref`
        and :attr:`state` in (default: new; an owner that computes the model itself, as
        :class:`~controller_service.rabic.RabicController` does, passes rows of its own)."""
        n = params.dof
        for name, a in (("ref", ref), ("state", state)):
            if a is not None and a.shape != (3, n):
                raise ValueError(f"{name} has shape {a.shape}, expected (3, {n})")
        self.params = params
        inv_Mr = 1.0 / np.asarray(params.Mr, dtype=np.float64)
        self._inv_Mr = inv_Mr
        self._unit_Mr = bool(np.all(inv_Mr == 1.0))  # Mr = I: τext/Mr is τext itself
        self._neg_KB = -np.vstack([np.asarray(params.Kr), np.asarray(params.Br)]) * inv_Mr
        self._tau_d_over_Mr = np.asarray(params.tau_d, dtype=np.float64) * inv_Mr
        self._any_tau_d = bool(np.any(self._tau_d_over_Mr != 0.0))
        self.state = np.zeros((3, n)) if state is None else state
        self.state.fill(0.0)
        self.delta = self.state[0]
        self.delta_dot = self.state[1]
        self.delta_ddot = self.state[2]
        self._pos_vel = self.state[0:2]
        self.ref = np.zeros((3, n)) if ref is None else ref
        self.ref.fill(0.0)
        self.theta_r = self.ref[0]
        self.theta_r_dot = self.ref[1]
        self.theta_r_ddot = self.ref[2]
        self._tmp2 = np.zeros((2, n))
        self._tmp2_rows = (self._tmp2[0], self._tmp2[1])
        self._tmp = np.zeros(n)
        self._dt_s = 0.0
        self._step = np.eye(2, 3)

    def joint_coefficients(self) -> list[tuple[float, float, float, float]]:
        """Per joint, as Python floats: (−Kr/Mr, −Br/Mr, 1/Mr, τd/Mr), so that
        δ̈ = (−Kr/Mr) δ + (−Br/Mr) δ̇ − τext/Mr + τd/Mr, the products formed as :meth:`update`
        forms them (for an owner that computes the model joint by joint)."""
        return list(
            zip(
                self._neg_KB[0].tolist(),
                self._neg_KB[1].tolist(),
                self._inv_Mr.tolist(),
                self._tau_d_over_Mr.tolist(),
                strict=True,
            )
        )

    def reset(self, delta: FloatArray | None = None, delta_dot: FloatArray | None = None) -> None:
        """Set δ and δ̇ (default zero: θr ≡ θd until contact)."""
        self.delta[:] = 0.0 if delta is None else delta
        self.delta_dot[:] = 0.0 if delta_dot is None else delta_dot
        self.delta_ddot[:] = 0.0

    def update(self, theta_d3: FloatArray, tau_ext_Nm: FloatArray) -> None:
        """Evaluate θr, θ̇r, θ̈r at the current δ, δ̇ for the given external torque.

        Args:
            theta_d3: rows θd, θ̇d, θ̈d, shape (3, dof).
            tau_ext_Nm: external joint torque [N m], shape (dof,).

        Call :meth:`advance` afterwards to integrate δ over one period.
        """
        # δ̈ = τd/Mr − τext/Mr − (Kr δ + Br δ̇)/Mr, summed as
        # (−Kr/Mr δ + −Br/Mr δ̇) − τext/Mr (+ τd/Mr): the same numbers (negation is exact),
        # without a subtraction from τd = 0
        dd = self.delta_ddot
        kb_rows = self._tmp2_rows
        np.multiply(self._neg_KB, self._pos_vel, out=self._tmp2)
        np.add(kb_rows[0], kb_rows[1], out=dd)
        if self._unit_Mr:
            dd -= tau_ext_Nm
        else:
            np.multiply(tau_ext_Nm, self._inv_Mr, out=self._tmp)
            dd -= self._tmp
        if self._any_tau_d:
            dd += self._tau_d_over_Mr
        np.add(theta_d3, self.state, out=self.ref)

    def advance(self, dt_s: float) -> None:
        """Integrate δ̇ and δ over ``dt_s`` (semi-implicit Euler)."""
        if dt_s != self._dt_s:
            self._dt_s = dt_s
            self._step = np.array([[1.0, dt_s, dt_s * dt_s], [0.0, 1.0, dt_s]])
        # [δ; δ̇] ← [[1, Δt, Δt²], [0, 1, Δt]] [δ; δ̇; δ̈]  (δ̇ first, then δ with the new δ̇)
        np.matmul(self._step, self.state, out=self._tmp2)
        self._pos_vel[...] = self._tmp2
