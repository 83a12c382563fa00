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

    def __init__(self, params: LimitParams, dt_s: float, last_Nm: FloatArray | None = None) -> None:
        """Set up the limiter; ``last_Nm``: array to keep :attr:`last_Nm` in (default: new)."""
        assert params.tau_rate_max_Nm_per_s is not None
        self.params = params
        self._tau_max = np.asarray(params.tau_max_Nm, dtype=np.float64)
        self._step_max = np.asarray(params.tau_rate_max_Nm_per_s, dtype=np.float64) * dt_s
        self._rate = params.rate_limited
        n = params.dof
        if last_Nm is not None and last_Nm.shape != (n,):
            raise ValueError(f"last_Nm has shape {last_Nm.shape}, expected ({n},)")
        self.last_Nm = np.zeros(n) if last_Nm is None else last_Nm
        self.last_Nm.fill(0.0)
        self.limited = np.zeros(n, dtype=bool)
        self.any_limited = False
        self._neg_tau_max = -self._tau_max
        # rows lo, hi: bounds of the next output (fixed at ∓τmax without a rate limit), and
        # what they are computed with in two-row numpy calls (see limit)
        self._bounds = np.vstack([self._neg_tau_max, self._tau_max])
        self._lo, self._hi = self._bounds
        self._pm_step = np.vstack([-self._step_max, self._step_max])
        inf = np.full(n, np.inf)
        self._floor = np.vstack([self._neg_tau_max, -inf])
        self._ceiling = np.vstack([inf, self._tau_max])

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
        tau_Nm[...] = self.limit(tau_Nm)
        return tau_Nm

    def limit(self, tau_Nm: FloatArray) -> FloatArray:
        """Limit ``tau_Nm`` into :attr:`last_Nm` (``tau_Nm`` is left as is) and return that."""
        last = self.last_Nm
        if self._rate:
            # [lo; hi] = [max(last − τ̇maxΔt, −τmax); min(last + τ̇maxΔt, τmax)], both rows per
            # call: the other row's floor is −inf, its ceiling +inf
            bounds = self._bounds
            bounds[...] = last
            bounds += self._pm_step
            np.maximum(bounds, self._floor, out=bounds)
            np.minimum(bounds, self._ceiling, out=bounds)
        # clip(τ, lo, hi); np.clip itself costs three times as much on a few joints
        np.maximum(tau_Nm, self._lo, out=last)
        np.minimum(last, self._hi, out=last)
        np.not_equal(tau_Nm, last, out=self.limited)
        self.any_limited = any(self.limited.tolist())  # on a few joints far cheaper than .any()
        return last
