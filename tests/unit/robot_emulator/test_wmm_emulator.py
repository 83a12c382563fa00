"""WMMEmulator: differential drive, wheel external torque, arm frame, braking."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from rabic_contract.robot import RobotState
from robot_emulator import fr3_model
from robot_emulator.scenes import WMMSceneParams
from robot_emulator.wmm import WHEEL_TAU_MAX_Nm, WMM_NOMINAL_Q_rad, WMMEmulator

# Obstacles for the wheel tests: only the table, moved in front of the base; the (welded)
# yellow box and the red box on it are parked far away.
FAR_XY_m = (4.0, 4.0)


@pytest.fixture(scope="module")
def free_wmm() -> WMMEmulator:
    return WMMEmulator(no_obstacle=True)


@pytest.fixture(scope="module")
def free_wmm_spheres() -> WMMEmulator:
    """Frictionless sphere casters (the default): the base turns in place with a few Nm."""
    return WMMEmulator(WMMSceneParams(caster_kind="sphere"), no_obstacle=True)


@pytest.fixture(scope="module")
def free_wmm_fixed() -> WMMEmulator:
    """Passive fixed-direction caster wheels (the option): they resist yaw."""
    return WMMEmulator(WMMSceneParams(caster_kind="fixed_wheel"), no_obstacle=True)


def test_meta_and_joint_order() -> None:
    robot = WMMEmulator(wheel_tau_max_Nm=30.0)
    meta = robot.meta
    assert meta.dof == 9
    assert meta.joint_names == ("wheel_right", "wheel_left", *fr3_model.JOINT_NAMES)
    assert meta.tau_max_Nm == (30.0, 30.0, *fr3_model.TAU_MAX_Nm)
    assert meta.tau_rate_max_Nm_per_s == (math.inf,) * 9
    assert meta.q_min_rad[:2] == (-math.inf, -math.inf)
    assert meta.gravity_compensated
    assert meta.scene == "A"
    assert "wmm_base_box" in robot.robot_geom_names()
    assert "wheel_right_geom" in robot.robot_geom_names()
    st = robot.reset()
    np.testing.assert_allclose(st.q_rad, WMM_NOMINAL_Q_rad)
    obs = robot.scene_observation()
    assert obs["box_on_support"] is True
    np.testing.assert_allclose(obs["base_pos_m"], [0, 0, 0.1])


def test_wheel_torque_clipped_without_rate_limit(free_wmm: WMMEmulator) -> None:
    free_wmm.reset()
    st = free_wmm.step(np.array([100.0, -100.0, 0, 0, 0, 0, 0, 0, 20.0]))
    assert st.torque_limited
    w = WHEEL_TAU_MAX_Nm
    np.testing.assert_allclose(st.tau_cmd_Nm, [w, -w, 0, 0, 0, 0, 0, 0, 12])
    # wheels get no gravity term, the arm does
    assert st.tau_measured_Nm[0] == w
    assert st.tau_measured_Nm[1] == -w
    assert abs(st.tau_measured_Nm[5] - st.tau_cmd_Nm[5]) > 1.0


def test_arm_gravity_compensation_can_be_off() -> None:
    robot = WMMEmulator(no_obstacle=True, arm_gravity_compensation=False)
    assert not robot.meta.gravity_compensated
    robot.reset()
    st = robot.step(np.ones(9))
    np.testing.assert_array_equal(st.tau_measured_Nm, st.tau_cmd_Nm)


def test_equal_wheel_angles_drive_straight(free_wmm: WMMEmulator) -> None:
    dq0 = np.zeros(9)
    dq0[:2] = 2.0  # start rolling: a standing start at 40 Nm would spin the wheels
    st = free_wmm.reset(dq0=dq0)
    r = free_wmm.scene_params.wheel_radius_m
    for k in range(1500):  # PD on equal wheel angles ramping at 2 rad/s
        target = 2.0 * k * 1e-3
        tau = np.zeros(9)
        tau[:2] = 60 * (target - st.q_rad[:2]) + 24 * (2.0 - st.dq_rad_per_s[:2])
        st = free_wmm.step(tau)
    obs = free_wmm.scene_observation()
    x, y, _ = obs["base_pos_m"]
    assert x == pytest.approx(r * st.q_rad[:2].mean(), rel=0.005)  # rolls, no slip
    assert x > 0.25
    assert abs(y) < 0.01 * x
    assert abs(obs["base_yaw_rad"]) < 0.01
    # floor contacts never count as external
    np.testing.assert_array_equal(st.tau_ext_Nm, np.zeros(9))
    assert st.contact_force_N == 0.0


def test_right_wheel_forward_turns_left(free_wmm_spheres: WMMEmulator, free_wmm_fixed: WMMEmulator) -> None:
    free_wmm_spheres.reset()
    tau = np.zeros(9)
    # the drive wheels carry most of the weight (sprung casters): turning in place must
    # overcome the scrub of the 5 cm wide wheels, ~4 Nm per wheel
    tau[:2] = (12.0, -12.0)
    for _ in range(500):
        free_wmm_spheres.step(tau)
    obs = free_wmm_spheres.scene_observation()
    assert obs["base_yaw_rad"] > 0.05
    assert abs(obs["base_pos_m"][0]) < 0.02
    # the optional passive fixed-direction caster wheels resist yaw (they must scrub
    # sideways): the same torques barely turn the base
    free_wmm_fixed.reset()
    for _ in range(500):
        free_wmm_fixed.step(tau)
    obs_fixed = free_wmm_fixed.scene_observation()
    assert 0.0 <= obs_fixed["base_yaw_rad"] < 0.1 * obs["base_yaw_rad"]
    assert abs(obs_fixed["base_pos_m"][0]) < 0.02


def test_reset_moves_the_base_with_its_wheels(free_wmm: WMMEmulator) -> None:
    dq0 = np.zeros(9)
    dq0[:2] = (2.0, 1.0)
    free_wmm.reset(dq0=dq0)
    p = free_wmm.scene_params
    qvel = free_wmm.data.qvel
    assert qvel[0] == pytest.approx(p.wheel_radius_m * 1.5)
    assert qvel[5] == pytest.approx(p.wheel_radius_m * 1.0 / (2 * p.half_track_m))


def _drive_into_table(
    table_xy: tuple[float, float], table_size: tuple[float, float, float], caster_kind: str = "sphere"
) -> list[RobotState]:
    """Drive straight ahead with 8 Nm per wheel; the states while touching the table."""
    scene = WMMSceneParams(
        caster_kind=caster_kind,
        table_xy_m=table_xy,
        table_size_m=table_size,
        yellow_box_xy_m=FAR_XY_m,
        red_box_xy_m=FAR_XY_m,
    )
    robot = WMMEmulator(scene)
    st = robot.reset()
    tau = np.zeros(9)
    tau[:2] = 8.0
    out = []
    for _ in range(1500):
        st = robot.step(tau)
        if st.contact_force_N > 0:
            out.append(st.copy())
            assert robot.scene_observation()["box_contact_force_N"] == 0.0  # table, not box
    return out


def test_wheel_tau_ext_positive_when_base_pushes_obstacle() -> None:
    contact = _drive_into_table((0.7, 0.0), (0.5, 0.4, 0.04))
    assert len(contact) > 100
    ext = np.array([s.tau_ext_Nm for s in contact])
    # robot-on-environment positive: pushing forward with the wheels -> τext_wheels > 0
    # stalled against it, each wheel's push balances its 8 Nm command (wheel damping is
    # negligible at rest), so the estimate should read about 8 Nm per wheel
    # (the passive caster wheels' lateral friction can hold a small yaw moment, so the two
    # table legs may carry slightly unequal shares: the sum is what must balance)
    np.testing.assert_allclose(ext[-200:, :2].mean(axis=0).sum(), 16.0, rtol=0.03)
    np.testing.assert_allclose(ext[-200:, :2].mean(axis=0), [8.0, 8.0], rtol=0.12)
    # centred obstacle: no yaw moment to speak of
    assert abs(ext[-200:, 0].mean() - ext[-200:, 1].mean()) < 0.2 * ext[-200:, 0].mean()
    # a contact on the base gives the arm joints no generalized force
    np.testing.assert_array_equal(ext[:, 2:], 0.0)


def test_wheel_tau_ext_yaw_sign_with_obstacle_on_the_right() -> None:
    contact = _drive_into_table((0.7, -0.35), (0.5, 0.3, 0.04), caster_kind="fixed_wheel")
    assert len(contact) > 50
    # stalled (the fixed caster wheels keep the base from yawing away; the first contact
    # samples are the impact transient on the 0.8 m base's corner)
    ext = np.array([s.tau_ext_Nm for s in contact[-200:]])
    # the blocked right wheel feels more of the push than the left one
    assert ext[:, 0].mean() > 0.5
    assert ext[:, 0].mean() > ext[:, 1].mean() + 0.5


def test_pose_ee_is_in_the_arm_base_frame(free_wmm_spheres: WMMEmulator) -> None:
    q0 = np.array(WMM_NOMINAL_Q_rad)
    q0[2] = 0.4
    st = free_wmm_spheres.reset(q0)
    tau = np.zeros(9)
    tau[:2] = (14.0, -8.0)
    for _ in range(600):
        st = free_wmm_spheres.step(tau)
    assert abs(free_wmm_spheres.scene_observation()["base_yaw_rad"]) > 0.01
    m = mujoco.MjModel.from_xml_string(fr3_model.fixed_base_model_xml())
    d = mujoco.MjData(m)
    d.qpos[:] = st.q_rad[2:]
    mujoco.mj_kinematics(m, d)
    t = st.pose_ee.reshape(4, 4, order="F")
    np.testing.assert_allclose(t[:3, 3], d.site_xpos[0], atol=1e-9)
    np.testing.assert_allclose(t[:3, :3], d.site_xmat[0].reshape(3, 3), atol=1e-9)


def test_deterministic_repeat_through_contact() -> None:
    def run() -> np.ndarray:
        robot = WMMEmulator(WMMSceneParams(red_box_mass_kg=5.0))
        dq0 = np.zeros(9)
        dq0[:2] = 2.0
        st = robot.reset(dq0=dq0)
        rows = []
        for k in range(1300):
            t = k * 1e-3
            target = np.array(WMM_NOMINAL_Q_rad)
            target[:2] = 8 * math.sin(0.2 * math.pi * t / 2.5)
            target[2] = 1.2 * math.sin(0.3 * math.pi * t / 2.5)
            st = robot.step(np.array([60, 60, 480, 600, 480, 480, 420, 480, 28.8]) * (target - st.q_rad))
            rows.append(np.concatenate([st.q_rad, st.tau_ext_Nm, [st.contact_force_N]]))
        return np.array(rows)

    a, b = run(), run()
    assert a[:, -1].max() > 0  # the run reached the red box
    np.testing.assert_array_equal(a, b)


def test_brake_stops_the_robot(free_wmm: WMMEmulator) -> None:
    dq0 = np.zeros(9)
    dq0[:2] = 2.0
    dq0[2] = 0.45
    free_wmm.reset(dq0=dq0)
    st = free_wmm.state()
    for _ in range(1500):
        st = free_wmm.brake()
    assert np.max(np.abs(st.dq_rad_per_s)) < 0.02
    assert abs(free_wmm.data.qvel[0]) < 0.005


def test_passive_caster_wheels_are_not_commanded() -> None:
    be = WMMEmulator(WMMSceneParams(no_obstacle=True, caster_kind="fixed_wheel"))
    m = be.model
    assert be.meta.joint_names[:2] == ("wheel_right", "wheel_left")
    assert len(be.meta.joint_names) == 9 and m.nu == 9
    roll = [m.joint(j).name for j in range(m.njnt) if m.joint(j).name.endswith("_roll")]
    assert len(roll) == 4 and not set(roll) & set(be.meta.joint_names)
    # the commanded joints come first (after the free joint), the passive hinges last
    arm_last = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "fr3_joint7")
    for name in roll:
        assert m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)] > m.jnt_dofadr[arm_last]
    dq0 = np.zeros(9)
    dq0[:2] = (2.0, 2.0)
    be.reset(dq0=dq0)
    for name in roll:  # they start rolling with the base (0.2 m/s on 3 cm wheels)
        adr = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]
        assert be.data.qvel[adr] == pytest.approx(0.2 / 0.03)
