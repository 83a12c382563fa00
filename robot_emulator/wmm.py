"""The wheeled mobile manipulator emulator (Scenarios A/B): differential drive + FR3.

Command order is the paper's ``[θR, θL, θ1..θ7]``: ``wheel_right, wheel_left,
fr3_joint1..7``. Both wheel hinges turn about the base's +y axis, so a positive wheel
angle rolls the base forward (+x, its heading). With wheel radius ``r`` and half track
``b`` (right wheel at ``y = −b``), the base twist is

    v = (r/2)(θ̇R + θ̇L),    ω_z = (r/2b)(θ̇R − θ̇L),

and by virtual work a base wrench (force ``F``, yaw moment ``Mz`` about the axle midpoint)
maps to wheel torques ``τR,L = (r/2)(heading · F) ± (r/2b) Mz``. The external wheel torque
is that map applied to the environment's wrench on the base (plus any direct generalized
force on the wheel hinges), negated: robot-on-environment positive, as for the arm.

The passive caster wheels (``WMMSceneParams.caster_kind = "fixed_wheel"``) are unactuated
hinges that exist only in the model: they are not commanded joints, come after the arm in
the model (the commanded joints keep their addresses), and their floor contacts, like the
drive wheels', are excluded from ``tau_ext``.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from rabic_contract.errors import ParameterError
from robot_emulator import fr3_model
from robot_emulator.mujoco_robot import FloatArray, MujocoRobot, RobotSpec
from robot_emulator.scenes import (
    BASE_BODY,
    BASE_JOINT,
    WHEEL_ACTUATORS,
    WHEEL_JOINTS,
    WMMSceneParams,
    caster_joints,
    wmm_scene_xml,
)

# Drive-wheel torque limit [Nm]: 2 τ / r = 160 N of traction for a ~105 kg robot (1.5 m/s²),
# enough to drive the paper's trajectories, less than the 0.9 · 20 kg · g = 177 N that keeps
# the 20 kg red box sliding (Scenario A.3: "the robot lacks sufficient actuation power to
# sustain the motion and overcome friction"; see WMMSceneParams).
WHEEL_TAU_MAX_Nm = 8.0

# The paper's arm pose (θ1 = 0 at t = 0) with the wheels at zero.
WMM_NOMINAL_Q_rad: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 1.7, -2.35, 0.0, 2.35, 0.23)


class WMMEmulator(MujocoRobot):
    """A torque-controlled differential-drive base carrying an FR3, 9 joints."""

    def __init__(
        self,
        scene: WMMSceneParams | None = None,
        *,
        no_obstacle: bool | None = None,
        robot_id: str = "wmm",
        scene_name: str | None = None,
        wheel_tau_max_Nm: float = WHEEL_TAU_MAX_Nm,
        wheel_dq_max_rad_per_s: float = 10.0,
        tau_rate_max_Nm_per_s: float = math.inf,
        arm_gravity_compensation: bool = True,
        tau_ext_cutoff_Hz: float = 30.0,
        q_nominal_rad: tuple[float, ...] = WMM_NOMINAL_Q_rad,
        brake_gain: float = 0.2,
    ) -> None:
        """Build the scene and the emulator.

        Args:
            scene: scene geometry (default :class:`WMMSceneParams()`, red box 2.5 kg).
            no_obstacle: if given, overrides ``scene.no_obstacle``.
            robot_id: id used in key expressions.
            scene_name: label for the meta (default ``"A"`` with obstacle, else ``"free"``).
            wheel_tau_max_Nm: wheel torque limit [Nm], > 0.
            wheel_dq_max_rad_per_s: wheel speed limit reported in the meta [rad/s].
            tau_rate_max_Nm_per_s: torque-rate limit on all joints [Nm/s]; default none,
                as in the paper's simulation.
            arm_gravity_compensation: the robot adds ``g(q)`` on the arm joints (wheels
                never get a gravity term).
            tau_ext_cutoff_Hz: low-pass cutoff of ``tau_ext`` [Hz].
            q_nominal_rad: default pose for :meth:`reset` [rad], 9 values.
            brake_gain: see :class:`RobotSpec`.
        """
        params = scene if scene is not None else WMMSceneParams()
        skip = params.no_obstacle if no_obstacle is None else no_obstacle
        for name, v in (
            ("wheel_tau_max_Nm", wheel_tau_max_Nm),
            ("wheel_dq_max_rad_per_s", wheel_dq_max_rad_per_s),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(name, f"got {v!r}", "finite > 0")
        if not (tau_rate_max_Nm_per_s > 0) or math.isnan(tau_rate_max_Nm_per_s):
            raise ParameterError(
                "tau_rate_max_Nm_per_s", f"got {tau_rate_max_Nm_per_s!r}", "> 0 or inf [Nm/s]"
            )
        wheel_tau = float(wheel_tau_max_Nm)
        wheel_dq = float(wheel_dq_max_rad_per_s)
        spec = RobotSpec(
            robot_id=robot_id,
            model_name="wmm",
            scene_name=scene_name if scene_name is not None else ("free" if skip else "A"),
            joint_names=WHEEL_JOINTS + fr3_model.JOINT_NAMES,
            actuator_names=WHEEL_ACTUATORS + fr3_model.ACTUATOR_NAMES,
            tau_max_Nm=(wheel_tau, wheel_tau, *fr3_model.TAU_MAX_Nm),
            tau_rate_max_Nm_per_s=(float(tau_rate_max_Nm_per_s),) * 9,
            q_min_rad=(-math.inf, -math.inf, *fr3_model.Q_MIN_rad),
            q_max_rad=(math.inf, math.inf, *fr3_model.Q_MAX_rad),
            dq_max_rad_per_s=(wheel_dq, wheel_dq, *fr3_model.DQ_MAX_rad_per_s),
            q_nominal_rad=tuple(float(v) for v in q_nominal_rad),
            gravity_compensated=(False, False) + (bool(arm_gravity_compensation),) * 7,
            robot_root_body=BASE_BODY,
            arm_base_body="fr3_link0",
            ee_site=fr3_model.EE_SITE,
            tau_ext_cutoff_Hz=tau_ext_cutoff_Hz,
            brake_gain=brake_gain,
        )
        self._r = params.wheel_radius_m
        self._b = params.half_track_m
        self._arm_mask = np.array((0.0, 0.0) + (1.0,) * 7)
        super().__init__(wmm_scene_xml(params, no_obstacle=skip), spec, params)

    def _bind(self) -> None:
        m = self._m
        jid = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, BASE_JOINT))
        self._base_qadr = int(m.jnt_qposadr[jid])
        self._base_vadr = int(m.jnt_dofadr[jid])
        self._base_body = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY))
        self._base_xmat = self._d.xmat[self._base_body]
        # passive caster wheels (not commanded): dof address and position in the base frame
        self._casters = [
            (int(m.jnt_dofadr[int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name))]), x, y)
            for name, x, y in caster_joints(self.scene_params)
        ]

    def _place_initial(self, q: FloatArray, dq: FloatArray) -> None:
        """Joints as given; the base at its scene pose, moving as its wheels roll."""
        super()._place_initial(q, dq)
        d, a, v = self._d, self._base_qadr, self._base_vadr
        d.qpos[a : a + 3] = self.scene_params.base_origin_m
        d.qpos[a + 3 : a + 7] = (1.0, 0.0, 0.0, 0.0)
        speed = 0.5 * self._r * (dq[0] + dq[1])
        yaw_rate = 0.5 * self._r / self._b * (dq[0] - dq[1])
        d.qvel[v : v + 6] = (speed, 0.0, 0.0, 0.0, 0.0, yaw_rate)
        r_caster = self.scene_params.caster_radius_m
        for adr, _, y in self._casters:  # passive wheels roll with the base, no slip
            d.qvel[adr] = (speed - yaw_rate * y) / r_caster

    def _map_external(self, qfrc_env: FloatArray, out: FloatArray) -> None:
        """Arm joints directly; wheels via the differential-drive Jacobian transpose."""
        np.take(qfrc_env, self._vadr, out=out)
        v = self._base_vadr
        xm = self._base_xmat  # row-major 3x3: heading (body x) is column 0
        f_heading = xm[0] * qfrc_env[v] + xm[3] * qfrc_env[v + 1] + xm[6] * qfrc_env[v + 2]
        m_z = qfrc_env[v + 5]  # free-joint torque is in the body frame; body z = yaw axis
        half_r = 0.5 * self._r
        out[0] += half_r * f_heading + half_r / self._b * m_z
        out[1] += half_r * f_heading - half_r / self._b * m_z

    def _brake_grav_mask(self) -> FloatArray:
        return self._arm_mask

    def scene_observation(self) -> dict[str, Any]:
        """As :meth:`MujocoRobot.scene_observation`, plus the base pose.

        Adds ``base_pos_m`` (body origin, axle height [m]) and ``base_yaw_rad``.
        """
        obs = super().scene_observation()
        xm = self._base_xmat
        obs["base_pos_m"] = [float(x) for x in self._d.xpos[self._base_body]]
        obs["base_yaw_rad"] = math.atan2(float(xm[3]), float(xm[0]))
        return obs
