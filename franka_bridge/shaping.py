"""The last checks before a torque reaches libfranka: finite, saturated, rate-limited.

The FR3 refuses torques beyond 87 / 12 Nm and torque rates beyond 1000 Nm/s (it stops
with a reflex), and libfranka raises on NaN. The bridge therefore shapes every torque it
writes - the controller's, the held one, the safe-stop damping - with the same limiter
as the emulator (:class:`rabic_contract.limits.TorqueLimiter`), relative to the
torque it sent last. A new motion starts from zero, as the robot does.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rabic_contract.limits import TorqueLimiter

FloatArray = NDArray[np.float64]

ROUNDING_SLACK_Nm = 1e-5
"""A request this close to a rate bound passes unchanged [Nm]. The robot reports the torque
it applied (``tau_J_d``) in single precision (franky-sim's is float32-exact in every cycle;
float32 resolves ~8e-6 Nm at 87 Nm), and a controller that limits its rate from that
``tau_J_d``, as libfranka's own limiter and this project's controller do, lands on a bound
that differs from the bridge's (from the torque sent, in double precision) by that rounding.
Clipping such a request changed a command by 1e-7 Nm for nothing (seen once in the bridge
test; a request beyond the bound by more than this is clipped to the bound exactly)."""


class TorqueShaper:
    """Turns any requested torque into one the robot accepts.

    Attributes:
        out: the torque to write [Nm], shape (dof,) (owned buffer, overwritten each call).
        limited: the last :meth:`shape` had to clip (magnitude or rate).
        guarded: requests refused as non-finite or of the wrong shape (the last sent
            torque was held instead).
    """

    def __init__(self, tau_max_Nm: FloatArray, tau_rate_max_Nm_per_s: FloatArray, period_s: float) -> None:
        """Set up the limits.

        Args:
            tau_max_Nm: magnitude limits [Nm], shape (dof,), > 0.
            tau_rate_max_Nm_per_s: rate limits [Nm/s], shape (dof,), > 0.
            period_s: control period [s], > 0.

        Raises:
            ParameterError: invalid limits.
        """
        self._limiter = TorqueLimiter(tau_max_Nm, tau_rate_max_Nm_per_s, period_s)
        n = self._limiter.dof
        self.out = np.zeros(n)
        self._hold = np.zeros(n)
        self._finite = np.zeros(n, dtype=bool)
        self._tau_max = np.array(tau_max_Nm, dtype=np.float64)
        self._diff = np.zeros(n)
        self._near = np.zeros(n, dtype=bool)
        self._inside = np.zeros(n, dtype=bool)
        self.limited = False
        self.guarded = 0

    @property
    def dof(self) -> int:
        """Number of joints."""
        return self._limiter.dof

    @property
    def last_Nm(self) -> FloatArray:
        """The torque sent last [Nm], shape (dof,) (read-only view; zero after :meth:`reset`)."""
        view = self._limiter.last_Nm.view()
        view.flags.writeable = False
        return view

    def reset(self) -> None:
        """A new motion: the previous torque is zero."""
        self._limiter.reset()
        self.out.fill(0.0)
        self.limited = False

    def shape(self, tau_Nm: FloatArray) -> FloatArray:
        """Limit ``tau_Nm`` [Nm], shape (dof,), into :attr:`out` and remember it as sent.

        A non-finite or wrongly shaped request is never passed on: the last sent torque is
        held (counted in :attr:`guarded`).
        """
        src = tau_Nm
        ok = isinstance(tau_Nm, np.ndarray) and tau_Nm.shape == self.out.shape
        if ok:
            try:
                ok = bool(np.isfinite(tau_Nm, out=self._finite).all())
            except TypeError:
                ok = False
        if not ok:
            self.guarded += 1
            np.copyto(self._hold, self._limiter.last_Nm)
            src = self._hold
        lim = self._limiter
        lim.limit(src, self.out)
        if lim.any_limited:
            self._pass_rounding(src)
        self.limited = lim.any_limited
        return self.out

    def _pass_rounding(self, src: FloatArray) -> None:
        """Undo the clipping of the joints whose request was within :data:`ROUNDING_SLACK_Nm`
        of the bound (and within ±τmax)."""
        lim, near = self._limiter, self._near
        np.subtract(self.out, src, out=self._diff)
        np.abs(self._diff, out=self._diff)
        np.less_equal(self._diff, ROUNDING_SLACK_Nm, out=near)
        np.abs(src, out=self._diff)
        np.less_equal(self._diff, self._tau_max, out=self._inside)
        near &= self._inside
        near &= lim.limited
        if near.any():
            np.copyto(self.out, src, where=near)
            lim.set_last(self.out)
            np.logical_not(near, out=self._inside)
            lim.limited &= self._inside
            lim.any_limited = bool(lim.limited.any())
