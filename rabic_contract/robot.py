"""The robot types every process shares (:class:`RobotMeta`, :class:`RobotState`, the
modes) and the interface of a steppable robot (:class:`RobotBackend`).

The emulators (FR3, mobile manipulator) implement :class:`RobotBackend`: the robot loop
(:mod:`robot_runtime.loop`) steps one per tick, in real time or lock-step, and so does the
in-process scenario runner. The real FR3 does not: libfranka paces its own 1 kHz cycle,
so the bridge (:mod:`franka_bridge`) runs its own loop around pylibfranka. The seam both
share is the robot side of the Zenoh interface, :mod:`robot_runtime.endpoint` (plus the
deadline monitor, the lease and the safe stop): the controller side only ever sees
:class:`RobotMeta` and :class:`RobotState` on the wire, whichever robot serves them.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class RobotMeta:
    """Static description of a robot, as served on its ``meta`` key.

    Attributes:
        robot_id: id used in key expressions.
        model: model name (``"fr3"``, ``"wmm"``, ``"fr3-real"``).
        joint_names: names in command order, length ``dof``.
        tau_max_Nm: symmetric torque limit per joint [Nm], shape (dof,).
        tau_rate_max_Nm_per_s: torque-rate limit per joint [Nm/s], shape (dof,); ``inf`` = none.
        q_min_rad, q_max_rad: joint position limits [rad] (wheels: ``-inf``/``inf``).
        dq_max_rad_per_s: joint velocity limits [rad/s].
        period_ns: control period [ns].
        gravity_compensated: whether the robot adds gravity compensation to commands.
        model_hash: hash of the model description, to tell models apart.
        scene: scene name (``"free"``, ``"A.1"`` ...).
    """

    robot_id: str
    model: str
    joint_names: tuple[str, ...]
    tau_max_Nm: tuple[float, ...]
    tau_rate_max_Nm_per_s: tuple[float, ...]
    q_min_rad: tuple[float, ...]
    q_max_rad: tuple[float, ...]
    dq_max_rad_per_s: tuple[float, ...]
    period_ns: int = 1_000_000
    gravity_compensated: bool = True
    model_hash: str = ""
    scene: str = ""

    @property
    def dof(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    @property
    def period_s(self) -> float:
        """Control period [s]."""
        return self.period_ns * 1e-9


def model_hash(text: str) -> str:
    """Short, stable hash of a model description (e.g. MJCF text)."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# Robot modes, as in libfranka's RobotMode (subset) plus the emulator's safe stop.
MODE_IDLE = "idle"
MODE_MOVE = "move"
MODE_REFLEX = "reflex"
MODE_ESTOP = "estop"
MODES = (MODE_IDLE, MODE_MOVE, MODE_REFLEX, MODE_ESTOP)


@dataclass(slots=True)
class RobotState:
    """One tick of robot state. Arrays have shape (dof,) unless stated.

    A backend owns its state object and overwrites it each step: copy what you keep.

    Attributes:
        tick: control tick counter since reset.
        time_s: simulated (or robot) time [s].
        q_rad, dq_rad_per_s: joint positions and velocities.
        tau_cmd_Nm: the user torque the robot applied this tick (after its own limits),
            without gravity.
        tau_measured_Nm: measured joint torque (libfranka ``tau_J``): user torque plus the
            robot's own gravity compensation.
        tau_ext_Nm: estimated external torque, robot-on-environment positive, low-pass filtered
            (libfranka ``tau_ext_hat_filtered``).
        pose_ee: end-effector pose in the robot's base frame, 4x4 column-major, shape (16,)
            (libfranka ``O_T_EE``).
        contact_force_N: magnitude of the total robot-environment contact force [N].
        mode: one of :data:`MODES`.
        reflex: a reflex (safe stop) is active.
        torque_limited: the robot had to clip the command this tick.
        success_rate: ``control_command_success_rate`` over the last 100 cycles, in [0, 1].
    """

    dof: int
    tick: int = 0
    time_s: float = 0.0
    q_rad: FloatArray = field(default_factory=lambda: np.zeros(0))
    dq_rad_per_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    tau_cmd_Nm: FloatArray = field(default_factory=lambda: np.zeros(0))
    tau_measured_Nm: FloatArray = field(default_factory=lambda: np.zeros(0))
    tau_ext_Nm: FloatArray = field(default_factory=lambda: np.zeros(0))
    pose_ee: FloatArray = field(default_factory=lambda: np.eye(4).reshape(-1, order="F"))
    contact_force_N: float = 0.0
    mode: str = MODE_MOVE
    reflex: bool = False
    torque_limited: bool = False
    success_rate: float = 1.0

    def __post_init__(self) -> None:
        n = self.dof
        for name in ("q_rad", "dq_rad_per_s", "tau_cmd_Nm", "tau_measured_Nm", "tau_ext_Nm"):
            if getattr(self, name).shape != (n,):
                setattr(self, name, np.zeros(n))

    def copy(self) -> RobotState:
        """A deep copy, safe to keep after the backend steps again."""
        return RobotState(
            dof=self.dof,
            tick=self.tick,
            time_s=self.time_s,
            q_rad=self.q_rad.copy(),
            dq_rad_per_s=self.dq_rad_per_s.copy(),
            tau_cmd_Nm=self.tau_cmd_Nm.copy(),
            tau_measured_Nm=self.tau_measured_Nm.copy(),
            tau_ext_Nm=self.tau_ext_Nm.copy(),
            pose_ee=self.pose_ee.copy(),
            contact_force_N=self.contact_force_N,
            mode=self.mode,
            reflex=self.reflex,
            torque_limited=self.torque_limited,
            success_rate=self.success_rate,
        )


class RobotBackend(Protocol):
    """A robot the loop steps itself (the emulators): what the robot loop and the scenario
    runner need of it."""

    @property
    def meta(self) -> RobotMeta:
        """Static description."""
        ...

    @property
    def scene_params(self) -> Any:
        """The parameters of its scene (a frozen dataclass), or None."""
        ...

    def reset(self, q0: FloatArray | None = None, dq0: FloatArray | None = None) -> RobotState:
        """Put the robot in its initial state (joint positions and velocities, default its
        nominal pose at rest) and return it."""
        ...

    def state(self) -> RobotState:
        """The current state (owned by the backend; copy to keep)."""
        ...

    def step(self, tau_Nm: FloatArray) -> RobotState:
        """Apply user torque ``tau_Nm`` (shape (dof,), no gravity) for one period."""
        ...

    def brake(self) -> RobotState:
        """Advance one period in the safe stop (joint damping / brakes)."""
        ...

    def scene_observation(self) -> dict[str, Any]:
        """Scene quantities for metrics (object poses, tilt, contact force)."""
        ...

    def describe(self) -> dict[str, Any]:
        """What a run's metrics record about the robot and its scene (JSON-ready)."""
        ...

    def close(self) -> None:
        """Release resources."""
        ...
