"""Torque saturation per joint and an optional torque-rate limit."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller_service.params import LimitParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class TorqueLimiter:
    """Clips a torque command to ±τmax and, if enabled, to ±τ̇max·Δt around the last output.

    Attributes:
        last_Nm: the last limited torque [N m], shape (dof,).
        limited: per joint, whether the last call changed the command.
    """

    def __init__(self, params: LimitParams, dt_s: float) -> None:
        assert params.tau_rate_max_Nm_per_s is not None
        self.params = params
        self._tau_max = np.asarray(params.tau_max_Nm, dtype=np.float64)
        self._step_max = np.asarray(params.tau_rate_max_Nm_per_s, dtype=np.float64) * dt_s
        self._rate = params.rate_limited
        n = params.dof
        self.last_Nm = np.zeros(n)
        self.limited = np.zeros(n, dtype=bool)
        self.any_limited = False
        self._neg_tau_max = -self._tau_max
        self._lo = np.zeros(n)
        self._hi = np.zeros(n)

    def reset(self, tau_prev_Nm: FloatArray | None = None) -> None:
        """Start from the torque the robot currently applies (default zero)."""
        if tau_prev_Nm is None:
            self.last_Nm[:] = 0.0
        else:
            np.clip(tau_prev_Nm, -self._tau_max, self._tau_max, out=self.last_Nm)
        self.limited[:] = False
        self.any_limited = False

    def apply(self, tau_Nm: FloatArray) -> FloatArray:
        """Limit ``tau_Nm`` in place and return it; updates :attr:`limited`, :attr:`last_Nm`."""
        last = self.last_Nm
        if self._rate:
            lo, hi = self._lo, self._hi
            np.subtract(last, self._step_max, out=lo)
            np.maximum(lo, self._neg_tau_max, out=lo)
            np.add(last, self._step_max, out=hi)
            np.minimum(hi, self._tau_max, out=hi)
            np.clip(tau_Nm, lo, hi, out=last)
        else:
            np.clip(tau_Nm, self._neg_tau_max, self._tau_max, out=last)
        np.not_equal(tau_Nm, last, out=self.limited)
        self.any_limited = bool(self.limited.any())
        tau_Nm[:] = last
        return tau_Nm
