"""The controller's own torque limits: the contract's :class:`TorqueLimiter` (the same
kernel the robot applies) built from a parameter set."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller_service.params import LimitParams
from rabic_contract.limits import TorqueLimiter

FloatArray = NDArray[np.float64]

__all__ = ["TorqueLimiter", "limiter_for"]


def limiter_for(params: LimitParams, dt_s: float, last_Nm: FloatArray | None = None) -> TorqueLimiter:
    """Saturation at ``params.tau_max_Nm`` and, if finite, the rate limit, per ``dt_s`` [s];
    ``last_Nm``: the array to keep the last output in (default: new)."""
    rate = params.tau_rate_max_Nm_per_s or (float("inf"),) * params.dof  # None: no rate limit
    return TorqueLimiter(params.tau_max_Nm, rate, dt_s, last_Nm)
