"""Preallocated per-step log of a closed-loop run (state, command, controller internals)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rabic_contract.robot import RobotState

FloatArray = NDArray[np.float64]

SCENE_DECIMATION = 10  # scene observations every 10 steps (10 ms)


@dataclass
class RunLog:
    """Arrays of shape (steps, dof) unless stated; row k = tick k (state k, command k)."""

    steps: int
    dof: int
    n_terms: int
    t_s: FloatArray = field(init=False)
    q: FloatArray = field(init=False)
    dq: FloatArray = field(init=False)
    tau_cmd: FloatArray = field(init=False)  # controller output sent at tick k
    tau_applied: FloatArray = field(init=False)  # what the robot applied at tick k (state k)
    tau_measured: FloatArray = field(init=False)
    tau_ext: FloatArray = field(init=False)
    theta_d: FloatArray = field(init=False)
    theta_r: FloatArray = field(init=False)
    xi1: FloatArray = field(init=False)
    xi2: FloatArray = field(init=False)
    z: FloatArray = field(init=False)
    psi_hat: FloatArray = field(init=False)
    phi_hat: FloatArray = field(init=False)  # (steps, dof, n_terms)
    contact_force: FloatArray = field(init=False)  # (steps,)
    torque_limited: NDArray[np.bool_] = field(init=False)  # (steps,)
    scene: list[dict[str, Any]] = field(default_factory=list)
    n: int = 0

    def __post_init__(self) -> None:
        s, d = self.steps, self.dof
        self.t_s = np.zeros(s)
        for name in (
            "q",
            "dq",
            "tau_cmd",
            "tau_applied",
            "tau_measured",
            "tau_ext",
            "theta_d",
            "theta_r",
            "xi1",
            "xi2",
            "z",
            "psi_hat",
        ):
            setattr(self, name, np.zeros((s, d)))
        self.phi_hat = np.zeros((s, d, self.n_terms))
        self.contact_force = np.zeros(s)
        self.torque_limited = np.zeros(s, dtype=bool)

    def record_state(self, k: int, state: RobotState) -> None:
        """Row k of the robot side."""
        self.t_s[k] = state.time_s
        self.q[k] = state.q_rad
        self.dq[k] = state.dq_rad_per_s
        self.tau_applied[k] = state.tau_cmd_Nm
        self.tau_measured[k] = state.tau_measured_Nm
        self.tau_ext[k] = state.tau_ext_Nm
        self.contact_force[k] = state.contact_force_N
        self.torque_limited[k] = state.torque_limited

    def record_controller(self, k: int, ctrl: Any) -> None:
        """Row k of the controller side (RABIC internals when present)."""
        self.tau_cmd[k] = ctrl.tau
        self.theta_d[k] = ctrl.theta_d
        self.theta_r[k] = ctrl.theta_r
        if ctrl.kind == "rabic":
            self.xi1[k] = ctrl.xi1
            self.xi2[k] = ctrl.xi2
            self.z[k] = ctrl.z
            self.psi_hat[k] = ctrl.psi_hat
            self.phi_hat[k] = ctrl.phi_hat

    def trim(self, n: int) -> None:
        """Keep only the first n rows (a run that stopped early)."""
        self.n = n
        for name, value in list(vars(self).items()):
            if isinstance(value, np.ndarray) and value.shape[:1] == (self.steps,):
                setattr(self, name, value[:n])
        self.steps = n
