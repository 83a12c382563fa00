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

    def __init__(
        self,
        tau_max_Nm: FloatArray,
        tau_rate_max_Nm_per_s: FloatArray,
        period_s: float,
        applied_Nm: FloatArray | None = None,
    ) -> None:
        """Set up the limiter.

        Args:
            tau_max_Nm: magnitude limits [Nm], shape (dof,), > 0.
            tau_rate_max_Nm_per_s: rate limits [Nm/s], shape (dof,), > 0 or ``inf``.
            period_s: control period [s], > 0.
            applied_Nm: array to keep :attr:`applied_Nm` in, shape (dof,) (e.g. the robot
                state's; :meth:`apply` into it saves a copy); default: a new one.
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
        self._step_max = rate * period_s
        self._rate_limited = bool(np.any(np.isfinite(rate)))
        if applied_Nm is None:
            applied_Nm = np.zeros_like(tau_max)
        elif applied_Nm.shape != tau_max.shape or applied_Nm.dtype != np.float64:
            raise ParameterError("applied_Nm", f"shape {applied_Nm.shape}", f"float64, shape {tau_max.shape}")
        self.applied_Nm = applied_Nm
        self.applied_Nm.fill(0.0)
        # rows lo, hi: bounds of the next applied torque (fixed at ∓τmax without a rate
        # limit), and what they are computed with in two-row numpy calls (see _bounds)
        self._bounds2 = np.vstack([-tau_max, tau_max])
        self._lo, self._hi = self._bounds2
        self._pm_step = np.vstack([-self._step_max, self._step_max])
        inf = np.full_like(tau_max, np.inf)
        self._floor = np.vstack([-tau_max, -inf])
        self._ceiling = np.vstack([inf, tau_max])
        self._shape = tau_max.shape
        self._flags = np.zeros(tau_max.shape, dtype=bool)
        self._limited = np.zeros_like(tau_max)  # scratch of check_and_apply
        self._float64 = np.dtype(np.float64)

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
            np.isfinite(tau_Nm, out=self._flags)
        except TypeError:
            raise ParameterError("tau_Nm", f"dtype {tau_Nm.dtype}", "a float array") from None
        if not all(self._flags.tolist()):  # on a few joints far cheaper than .all()
            raise ParameterError("tau_Nm", "non-finite entries", "finite torques [Nm]")

    def check_and_apply(self, tau_Nm: FloatArray, out: FloatArray) -> bool:
        """:meth:`check` then :meth:`apply`, with the finiteness test only where it can fail.

        The limited torque is formed first; a NaN stays NaN and ±inf is clipped, so every
        non-finite entry also differs from its limited value. Only when some entry differs
        is ``tau_Nm`` tested; until then nothing but scratch has been written, so a rejected
        command changes nothing.

        Raises:
            ParameterError: (a ``ValueError``) as :meth:`check`.
        """
        if type(tau_Nm) is not np.ndarray or tau_Nm.shape != self._shape or tau_Nm.dtype != self._float64:
            self.check(tau_Nm)
            return self.apply(tau_Nm, out)
        limited = self._limited
        self._bounds()
        np.maximum(tau_Nm, self._lo, out=limited)
        np.minimum(limited, self._hi, out=limited)
        np.not_equal(limited, tau_Nm, out=self._flags)
        any_limited = any(self._flags.tolist())
        if any_limited:
            self.check(tau_Nm)
        out[...] = limited
        if out is not self.applied_Nm:
            self.applied_Nm[...] = out
        return any_limited

    def apply(self, tau_Nm: FloatArray, out: FloatArray) -> bool:
        """Limit ``tau_Nm`` into ``out`` and remember it as the applied torque.

        Args:
            tau_Nm: checked user torque [Nm], shape (dof,).
            out: receives the applied torque [Nm], shape (dof,); not ``tau_Nm`` itself (it
                may be :attr:`applied_Nm`).

        Returns:
            Whether any entry had to be clipped.
        """
        self._bounds()
        np.maximum(tau_Nm, self._lo, out=out)
        np.minimum(out, self._hi, out=out)
        np.not_equal(out, tau_Nm, out=self._flags)
        if out is not self.applied_Nm:
            self.applied_Nm[...] = out
        return any(self._flags.tolist())

    def _bounds(self) -> None:
        """lo, hi = max(applied − rate·Δt, −τmax), min(applied + rate·Δt, τmax).

        Both rows per numpy call: the other row's floor is −inf, its ceiling +inf.
        """
        if self._rate_limited:
            bounds = self._bounds2
            bounds[...] = self.applied_Nm
            bounds += self._pm_step
            np.maximum(bounds, self._floor, out=bounds)
            np.minimum(bounds, self._ceiling, out=bounds)

    def set_applied(self, tau_Nm: FloatArray) -> None:
        """Record a torque the robot applied on its own (e.g. braking) [Nm], shape (dof,)."""
        np.copyto(self.applied_Nm, tau_Nm)
