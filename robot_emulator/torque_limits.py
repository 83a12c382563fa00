"""The robot-side torque checks of libfranka's torque mode: finite, magnitude, rate."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import ParameterError

FloatArray = NDArray[np.float64]


class TorqueLimiter:
    """Clips a user torque to ``±tau_max`` and its change per period to ``rate · Δt``.

    The rate limit is relative to the previously *applied* torque, as on the robot.

    Attributes:
        tau_max_Nm: symmetric magnitude limit [Nm], shape (dof,).
        tau_rate_max_Nm_per_s: rate limit [Nm/s], shape (dof,); ``inf`` disables it.
        applied_Nm: the last applied torque [Nm], shape (dof,).
    """

    def __init__(self, tau_max_Nm: FloatArray, tau_rate_max_Nm_per_s: FloatArray, period_s: float) -> None:
        """Set up the limiter.

        Args:
            tau_max_Nm: magnitude limits [Nm], shape (dof,), > 0.
            tau_rate_max_Nm_per_s: rate limits [Nm/s], shape (dof,), > 0 or ``inf``.
            period_s: control period [s], > 0.
        """
        tau_max = np.asarray(tau_max_Nm, dtype=np.float64).copy()
        rate = np.asarray(tau_rate_max_Nm_per_s, dtype=np.float64).copy()
        if tau_max.ndim != 1 or not np.all(np.isfinite(tau_max)) or np.any(tau_max <= 0):
            raise ParameterError("tau_max_Nm", f"got {tau_max!r}", "finite values > 0, shape (dof,)")
        if rate.shape != tau_max.shape or np.any(np.isnan(rate)) or np.any(rate <= 0):
            raise ParameterError("tau_rate_max_Nm_per_s", f"got {rate!r}", "values > 0 or inf, shape (dof,)")
        if not (math.isfinite(period_s) and period_s > 0):
            raise ParameterError("period_s", f"got {period_s!r}", "> 0 [s]")
        self.tau_max_Nm = tau_max
        self.tau_rate_max_Nm_per_s = rate
        self._neg_tau_max = -tau_max
        self._step_max = rate * period_s
        self._rate_limited = bool(np.any(np.isfinite(rate)))
        self.applied_Nm = np.zeros_like(tau_max)
        self._lo = -tau_max
        self._hi = tau_max.copy()
        self._shape = tau_max.shape
        self._flags = np.zeros(tau_max.shape, dtype=bool)

    @property
    def dof(self) -> int:
        """Number of joints."""
        return int(self.tau_max_Nm.shape[0])

    def reset(self) -> None:
        """Forget the previous torque (the robot starts from zero torque)."""
        self.applied_Nm.fill(0.0)

    def check(self, tau_Nm: FloatArray) -> None:
        """Reject a command that is not a finite (dof,) numeric vector.

        Raises:
            ParameterError: (a ``ValueError``) on wrong shape or non-finite entries.
        """
        if not isinstance(tau_Nm, np.ndarray) or tau_Nm.shape != self._shape:
            shape = getattr(tau_Nm, "shape", None)
            raise ParameterError("tau_Nm", f"shape {shape}", f"a float array of shape ({self.dof},)")
        try:
            finite = np.isfinite(tau_Nm, out=self._flags).all()
        except TypeError:
            raise ParameterError("tau_Nm", f"dtype {tau_Nm.dtype}", "a float array") from None
        if not finite:
            raise ParameterError("tau_Nm", "non-finite entries", "finite torques [Nm]")

    def apply(self, tau_Nm: FloatArray, out: FloatArray) -> bool:
        """Limit ``tau_Nm`` into ``out`` and remember it as the applied torque.

        Args:
            tau_Nm: checked user torque [Nm], shape (dof,).
            out: receives the applied torque [Nm], shape (dof,); not ``tau_Nm`` itself.

        Returns:
            Whether any entry had to be clipped.
        """
        lo, hi = self._lo, self._hi
        if self._rate_limited:
            np.subtract(self.applied_Nm, self._step_max, out=lo)
            np.maximum(lo, self._neg_tau_max, out=lo)
            np.add(self.applied_Nm, self._step_max, out=hi)
            np.minimum(hi, self.tau_max_Nm, out=hi)
        np.maximum(tau_Nm, lo, out=out)
        np.minimum(out, hi, out=out)
        limited = bool(np.not_equal(out, tau_Nm, out=self._flags).any())
        np.copyto(self.applied_Nm, out)
        return limited

    def set_applied(self, tau_Nm: FloatArray) -> None:
        """Record a torque the robot applied on its own (e.g. braking) [Nm], shape (dof,)."""
        np.copyto(self.applied_Nm, tau_Nm)
