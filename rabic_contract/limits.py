"""Joint torque limits as libfranka's torque mode enforces them: finite, magnitude, rate.

One :class:`TorqueLimiter` serves every place a torque is limited: the controller's own
saturation before a command leaves it (:mod:`controller_service.limits` builds it from a
parameter set), the emulated robot's checks of every command it applies, and the FR3
bridge's last checks before a torque reaches libfranka.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import ParameterError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class TorqueLimiter:
    """Clips a torque to ``±tau_max`` and its change per period to ``rate · Δt`` around the
    last limited torque (the robot's rule: relative to what it last applied).

    Attributes:
        tau_max_Nm: symmetric magnitude limit [Nm], shape (dof,).
        tau_rate_max_Nm_per_s: rate limit [Nm/s], shape (dof,); ``inf`` disables it.
        last_Nm: the last limited torque [Nm], shape (dof,) (the rate limit's reference).
        limited: per joint, whether the last :meth:`limit` changed the command.
        any_limited: whether any entry of :attr:`limited` is set.
    """

    def __init__(
        self,
        tau_max_Nm: FloatArray | tuple[float, ...],
        tau_rate_max_Nm_per_s: FloatArray | tuple[float, ...],
        period_s: float,
        last_Nm: FloatArray | None = None,
    ) -> None:
        """Set up the limiter.

        Args:
            tau_max_Nm: magnitude limits [Nm], shape (dof,), > 0.
            tau_rate_max_Nm_per_s: rate limits [Nm/s], shape (dof,), > 0 or ``inf``.
            period_s: control period [s], > 0.
            last_Nm: array to keep :attr:`last_Nm` in, shape (dof,), float64 (e.g. a row of
                the owner's state array, so that limiting into it saves a copy); default: new.

        Raises:
            ParameterError: invalid limits or buffer.
        """
        tau_max = np.array(tau_max_Nm, dtype=np.float64)
        rate = np.array(tau_rate_max_Nm_per_s, dtype=np.float64)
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
        if last_Nm is None:
            last_Nm = np.zeros_like(tau_max)
        elif last_Nm.shape != tau_max.shape or last_Nm.dtype != np.float64:
            raise ParameterError("last_Nm", f"shape {last_Nm.shape}", f"float64, shape {tau_max.shape}")
        self.last_Nm = last_Nm
        self.last_Nm.fill(0.0)
        self.limited = np.zeros(tau_max.shape, dtype=bool)
        self.any_limited = False
        # rows lo, hi: bounds of the next output (fixed at ∓τmax without a rate limit), and
        # what they are computed with in two-row numpy calls (see _bounds)
        self._bounds2 = np.vstack([-tau_max, tau_max])
        self._lo, self._hi = self._bounds2
        self._pm_step = np.vstack([-self._step_max, self._step_max])
        inf = np.full_like(tau_max, np.inf)
        self._floor = np.vstack([-tau_max, -inf])
        self._ceiling = np.vstack([inf, tau_max])
        self._shape = tau_max.shape
        self._finite = np.zeros(tau_max.shape, dtype=bool)
        self._differs = np.zeros(tau_max.shape, dtype=bool)  # scratch of check_and_limit
        self._scratch = np.zeros_like(tau_max)
        self._float64 = np.dtype(np.float64)

    @property
    def dof(self) -> int:
        """Number of joints."""
        return int(self.tau_max_Nm.shape[0])

    @property
    def rate_limited(self) -> bool:
        """Whether any joint has a finite rate limit."""
        return self._rate_limited

    def joint_limits(self) -> list[tuple[float, float]]:
        """Per joint, as Python floats: (τmax, rate·Δt), for an owner that limits joint by
        joint itself (lo, hi = max(last − rate·Δt, −τmax), min(last + rate·Δt, τmax), as
        :meth:`limit`), writing :attr:`last_Nm` and then calling :meth:`record_limited`."""
        return list(zip(self.tau_max_Nm.tolist(), self._step_max.tolist(), strict=True))

    def record_limited(self, limited: list[bool], any_limited: bool) -> None:
        """Record which joints an owner's own limiting changed (see :meth:`joint_limits`);
        free on the usual tick, where neither this one nor the last clipped a joint."""
        if any_limited or self.any_limited:
            self.limited[:] = limited
            self.any_limited = any_limited

    def reset(self, tau_prev_Nm: FloatArray | None = None) -> None:
        """Start from the torque applied now (clipped to ±τmax; default zero)."""
        if tau_prev_Nm is None:
            self.last_Nm.fill(0.0)
        else:
            np.clip(tau_prev_Nm, -self.tau_max_Nm, self.tau_max_Nm, out=self.last_Nm)
        self.limited[:] = False
        self.any_limited = False

    def set_last(self, tau_Nm: FloatArray) -> None:
        """Record a torque applied by other means (e.g. braking) [Nm], shape (dof,)."""
        np.copyto(self.last_Nm, tau_Nm)

    def check(self, tau_Nm: FloatArray) -> None:
        """Reject a torque that is not a finite (dof,) float array.

        Raises:
            ParameterError: (a ``ValueError``) on a wrong shape or type, or non-finite entries.
        """
        if not isinstance(tau_Nm, np.ndarray) or tau_Nm.shape != self._shape:
            shape = getattr(tau_Nm, "shape", None)
            raise ParameterError("tau_Nm", f"shape {shape}", f"a float array of shape ({self.dof},)")
        try:
            np.isfinite(tau_Nm, out=self._finite)
        except TypeError:
            raise ParameterError("tau_Nm", f"dtype {tau_Nm.dtype}", "a float array") from None
        if not all(self._finite.tolist()):  # on a few joints far cheaper than .all()
            raise ParameterError("tau_Nm", "non-finite entries", "finite torques [Nm]")

    def limit(self, tau_Nm: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """Limit an already checked ``tau_Nm`` into ``out`` (default :attr:`last_Nm`) and
        remember it as the last torque; ``tau_Nm`` itself is left as is.

        Args:
            tau_Nm: torque [Nm], shape (dof,), finite.
            out: receives the limited torque, shape (dof,); not ``tau_Nm`` itself.

        Returns:
            ``out``. :attr:`limited` and :attr:`any_limited` say what was clipped.
        """
        last = self.last_Nm
        dst = last if out is None else out
        self._bounds()
        # clip(τ, lo, hi); np.clip itself costs three times as much on a few joints
        np.maximum(tau_Nm, self._lo, out=dst)
        np.minimum(dst, self._hi, out=dst)
        np.not_equal(tau_Nm, dst, out=self.limited)
        self.any_limited = any(self.limited.tolist())  # on a few joints far cheaper than .any()
        if dst is not last:
            last[...] = dst
        return dst

    def check_and_limit(self, tau_Nm: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """:meth:`check` then :meth:`limit`, with the finiteness test only where it can fail.

        The limited torque is formed in scratch first; a NaN stays NaN and ±inf is clipped,
        so every non-finite entry also differs from its limited value. Only when some entry
        differs is ``tau_Nm`` tested; until then nothing but scratch has been written, so a
        rejected torque changes nothing.

        Raises:
            ParameterError: (a ``ValueError``) as :meth:`check`.
        """
        if type(tau_Nm) is not np.ndarray or tau_Nm.shape != self._shape or tau_Nm.dtype != self._float64:
            self.check(tau_Nm)
            return self.limit(tau_Nm, out)
        limited = self._scratch
        self._bounds()
        np.maximum(tau_Nm, self._lo, out=limited)
        np.minimum(limited, self._hi, out=limited)
        differs = self._differs
        np.not_equal(limited, tau_Nm, out=differs)
        any_limited = any(differs.tolist())
        if any_limited:
            self.check(tau_Nm)
        self.limited[...] = differs
        self.any_limited = any_limited
        last = self.last_Nm
        dst = last if out is None else out
        dst[...] = limited
        if dst is not last:
            last[...] = dst
        return dst

    def _bounds(self) -> None:
        """lo, hi = max(last − rate·Δt, −τmax), min(last + rate·Δt, τmax).

        Both rows per numpy call: the other row's floor is −inf, its ceiling +inf.
        """
        if self._rate_limited:
            bounds = self._bounds2
            bounds[...] = self.last_Nm
            bounds += self._pm_step
            np.maximum(bounds, self._floor, out=bounds)
            np.minimum(bounds, self._ceiling, out=bounds)
