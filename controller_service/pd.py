"""The PD baseline: τ = kp (θd − θ) + kd (θ̇d − θ̇), then the torque limits."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller_service.limits import limiter_for
from controller_service.params import PDParams
from controller_service.trajectories import SineTrajectory

FloatArray = NDArray[np.float64]


class PDController:
    """Joint PD. Attributes after :meth:`compute`: ``theta_d``, ``e`` (θd − θ), ``tau``.

    ``tau`` is the limiter's memory of its last output too: read, do not modify.
    """

    kind = "pd"

    def __init__(self, params: PDParams, trajectory: SineTrajectory, dt_s: float) -> None:
        if trajectory.dof != params.dof:
            raise ValueError(f"trajectory has {trajectory.dof} joints, params {params.dof}")
        n = params.dof
        self.params = params
        self.dof = n
        self.dt_s = dt_s
        self.trajectory = trajectory
        self._traj = trajectory.evaluator()
        self.tau = np.zeros(n)
        self.limiter = limiter_for(params.limits, dt_s, last_Nm=self.tau)
        self._kp = np.asarray(params.kp, dtype=np.float64)
        self._kd = np.asarray(params.kd, dtype=np.float64)
        self.theta_d = self._traj.q
        self.theta_r = self._traj.q
        self.e = np.zeros(n)
        self._v = np.zeros(n)
        self._tmp = np.zeros(n)

    @property
    def params_name(self) -> str:
        """Name of the parameter set."""
        return self.params.name

    def signals(self) -> dict[str, FloatArray]:
        """The live buffers of θd, e = θd − θ and τ (see
        :meth:`controller_service.base.Controller.signals`)."""
        return {"theta_d": self.theta_d, "e": self.e, "tau": self.tau}

    def reset(
        self,
        t_s: float,
        q_rad: FloatArray,
        dq_rad_per_s: FloatArray,
        tau_prev_Nm: FloatArray | None = None,
        *,
        align_reference: bool = True,
    ) -> None:
        """(Re)start; PD has no integrators, the rate limiter starts from ``tau_prev``."""
        del t_s, q_rad, dq_rad_per_s, align_reference
        self.limiter.reset(tau_prev_Nm)  # self.tau is its last_Nm

    def compute(
        self, t_s: float, q_rad: FloatArray, dq_rad_per_s: FloatArray, tau_ext_Nm: FloatArray
    ) -> FloatArray:
        """One tick; ``tau_ext_Nm`` is ignored (PD is contact-unaware)."""
        del tau_ext_Nm
        traj = self._traj
        traj.evaluate(t_s)
        self.theta_d = traj.q
        np.subtract(traj.q, q_rad, out=self.e)
        v = self._v
        np.multiply(self._kp, self.e, out=v)
        np.subtract(traj.dq, dq_rad_per_s, out=self._tmp)
        self._tmp *= self._kd
        v += self._tmp
        return self.limiter.limit(v)  # into self.tau
