"""What every controller offers to the loop that runs it, and the factory."""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from controller_service.params import ControllerParams, PDParams, RabicParams
from controller_service.pd import PDController
from controller_service.rabic import RabicController
from controller_service.trajectories import SineTrajectory
from rabic_contract.limits import TorqueLimiter

FloatArray = NDArray[np.float64]


class Controller(Protocol):
    """A joint-torque controller tracking a trajectory (RABIC or PD)."""

    kind: str
    dof: int
    tau: FloatArray
    e: FloatArray
    trajectory: SineTrajectory
    limiter: TorqueLimiter

    @property
    def params_name(self) -> str:
        """Name of the parameter set."""
        ...

    @property
    def theta_d(self) -> FloatArray:
        """θd of the last tick [rad]."""
        ...

    @property
    def theta_r(self) -> FloatArray:
        """θr of the last tick [rad] (θd for PD)."""
        ...

    def signals(self) -> dict[str, FloatArray]:
        """The live buffers of the controller's signals, by name (overwritten each tick: copy
        to keep). Always ``theta_d`` [rad], ``e`` [rad] (the tracking error it acts on),
        ``tau`` [N m] (its last limited command); RABIC also ``theta_r`` [rad], ``xi1``,
        ``xi2``, ``z``, ``phi_hat`` (dof, n_terms) and ``psi_hat``. A controller without
        an impedance reference has no ``theta_r`` (it tracks θd itself)."""
        ...

    def reset(
        self,
        t_s: float,
        q_rad: FloatArray,
        dq_rad_per_s: FloatArray,
        tau_prev_Nm: FloatArray | None = None,
        *,
        align_reference: bool = True,
    ) -> None:
        """(Re)start on a robot at ``q, dq`` that applies ``tau_prev``."""
        ...

    def compute(
        self, t_s: float, q_rad: FloatArray, dq_rad_per_s: FloatArray, tau_ext_Nm: FloatArray
    ) -> FloatArray:
        """One tick; returns the limited torque (owned buffer)."""
        ...


def warm_up(ctrl: Controller, steps: int = 300) -> None:
    """Run ``ctrl`` on a synthetic state at rest so its first real ticks are not slow (first
    numpy calls, page faults); reset it on the first real state afterwards."""
    q = np.zeros(ctrl.dof)
    ctrl.reset(0.0, q, q, q)
    for k in range(steps):
        ctrl.compute(k * 1e-3, q, q, q)


def make_controller(params: ControllerParams, trajectory: SineTrajectory, dt_s: float) -> Controller:
    """Build the controller the parameters describe."""
    if isinstance(params, RabicParams):
        return RabicController(params, trajectory, dt_s)
    if isinstance(params, PDParams):
        return PDController(params, trajectory, dt_s)
    raise TypeError(f"unknown parameter type {type(params).__name__}")
