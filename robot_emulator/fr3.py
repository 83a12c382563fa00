"""The fixed-base FR3 emulator (Scenarios C/D, free space)."""

from __future__ import annotations

import math

from rabic_contract.errors import ParameterError
from robot_emulator import fr3_model
from robot_emulator.mujoco_robot import MujocoRobot, RobotSpec
from robot_emulator.scenes import FR3SceneParams, fr3_scene_xml

# θd(0) of the paper's Scenario C/D trajectory; the obstacle is placed relative to it.
FR3_SCENARIO_C_Q0_rad: tuple[float, ...] = (0.0, 0.38, 1.01, -2.3, -0.51, 2.45, 1.17)


class FR3Emulator(MujocoRobot):
    """A torque-controlled FR3 on a fixed base, 7 joints ``fr3_joint1..7``.

    Behaves like libfranka's torque mode: the command is checked, clipped to 87/12 Nm and
    rate-limited (default 1000 Nm/s), and the robot adds gravity compensation itself.
    """

    def __init__(
        self,
        scene: FR3SceneParams | None = None,
        *,
        no_obstacle: bool | None = None,
        robot_id: str = "fr3",
        scene_name: str | None = None,
        tau_rate_max_Nm_per_s: float = fr3_model.TAU_RATE_MAX_Nm_per_s,
        tau_ext_cutoff_Hz: float = 30.0,
        q_nominal_rad: tuple[float, ...] = FR3_SCENARIO_C_Q0_rad,
        brake_gain: float = 0.2,
        friction_compensation: float = 0.0,
    ) -> None:
        """Build the scene and the emulator.

        Args:
            scene: scene geometry (default :class:`FR3SceneParams()`, with the obstacle).
            no_obstacle: if given, overrides ``scene.no_obstacle``.
            robot_id: id used in key expressions.
            scene_name: label for the meta (default ``"C"`` with obstacle, else ``"free"``).
            tau_rate_max_Nm_per_s: torque-rate limit [Nm/s], > 0; ``math.inf`` disables it.
            tau_ext_cutoff_Hz: low-pass cutoff of ``tau_ext`` [Hz].
            q_nominal_rad: default pose for :meth:`reset` [rad], 7 values.
            brake_gain: see :class:`RobotSpec`.
            friction_compensation: fraction in [0, 1] of the joint Coulomb friction
                (``frictionloss``, FR3_DATA.md) that the robot compensates itself, as the
                real FR3 adds ``τf`` to the command (FR3_DATA.md: ``τc = τd + τf + τg``). It
                is emulated exactly, without chatter, by scaling the model's
                ``frictionloss`` by ``1 − friction_compensation``.
        """
        params = scene if scene is not None else FR3SceneParams()
        skip = params.no_obstacle if no_obstacle is None else no_obstacle
        if not (tau_rate_max_Nm_per_s > 0) or math.isnan(tau_rate_max_Nm_per_s):
            raise ParameterError(
                "tau_rate_max_Nm_per_s", f"got {tau_rate_max_Nm_per_s!r}", "> 0 or inf [Nm/s]"
            )
        n = fr3_model.N_JOINTS
        spec = RobotSpec(
            robot_id=robot_id,
            model_name="fr3",
            scene_name=scene_name if scene_name is not None else ("free" if skip else "C"),
            joint_names=fr3_model.JOINT_NAMES,
            actuator_names=fr3_model.ACTUATOR_NAMES,
            tau_max_Nm=fr3_model.TAU_MAX_Nm,
            tau_rate_max_Nm_per_s=(float(tau_rate_max_Nm_per_s),) * n,
            q_min_rad=fr3_model.Q_MIN_rad,
            q_max_rad=fr3_model.Q_MAX_rad,
            dq_max_rad_per_s=fr3_model.DQ_MAX_rad_per_s,
            q_nominal_rad=tuple(float(v) for v in q_nominal_rad),
            gravity_compensated=(True,) * n,
            robot_root_body="fr3_link0",
            arm_base_body="fr3_link0",
            ee_site=fr3_model.EE_SITE,
            tau_ext_cutoff_Hz=tau_ext_cutoff_Hz,
            brake_gain=brake_gain,
        )
        if not (math.isfinite(friction_compensation) and 0.0 <= friction_compensation <= 1.0):
            raise ParameterError("friction_compensation", f"got {friction_compensation!r}", "0 <= c <= 1")
        self.friction_compensation = float(friction_compensation)
        super().__init__(fr3_scene_xml(params, no_obstacle=skip), spec, params)

    def _bind(self) -> None:
        """Apply the friction compensation to the compiled model (before the first reset)."""
        if self.friction_compensation:
            self._m.dof_frictionloss[self._vadr] *= 1.0 - self.friction_compensation
