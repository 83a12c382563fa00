"""The reference impedance model (Eq. 4).

With δ = θr − θd:  Mr δ̈ + Br δ̇ + Kr δ = τd − Jᵀfe, per joint (diagonal). The model is
driven by the measured external joint torque ``tau_ext`` (robot-on-environment positive,
the sign of libfranka's ``tau_ext_hat_filtered``), so contact moves θr away from the
obstacle. Integrated with semi-implicit Euler at the control period, joint by joint, by
:meth:`controller_service.rabic.RabicController.compute` (step 1 and step 7 of its table):
this class holds the model's coefficients and its buffers.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller_service.params import ImpedanceParams

FloatArray = NDArray[np.float64]


class ReferenceModel:
    """Per-joint reference impedance model: its coefficients and its buffers of θr, θ̇r, θ̈r
    and δ, δ̇, δ̈ (overwritten each tick by the controller that integrates it; copy to keep).

    Attributes:
        state: rows δ = θr − θd [rad], δ̇ [rad/s], δ̈ [rad/s^2], shape (3, dof).
        ref: rows θr, θ̇r, θ̈r of the last tick, shape (3, dof).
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
        self._neg_KB = -np.vstack([np.asarray(params.Kr), np.asarray(params.Br)]) * inv_Mr
        self._tau_d_over_Mr = np.asarray(params.tau_d, dtype=np.float64) * inv_Mr
        self.state = np.zeros((3, n)) if state is None else state
        self.state.fill(0.0)
        self.delta = self.state[0]
        self.delta_dot = self.state[1]
        self.delta_ddot = self.state[2]
        self.ref = np.zeros((3, n)) if ref is None else ref
        self.ref.fill(0.0)
        self.theta_r = self.ref[0]
        self.theta_r_dot = self.ref[1]
        self.theta_r_ddot = self.ref[2]

    def joint_coefficients(self) -> list[tuple[float, float, float, float]]:
        """Per joint, as Python floats: (−Kr/Mr, −Br/Mr, 1/Mr, τd/Mr), so that
        δ̈ = (−Kr/Mr) δ + (−Br/Mr) δ̇ − τext/Mr + τd/Mr (for the owner that computes the
        model joint by joint)."""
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
