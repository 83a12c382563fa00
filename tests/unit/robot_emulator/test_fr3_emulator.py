"""FR3Emulator: torque-mode semantics, gravity compensation, external torque, braking."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from rabic_contract.errors import ParameterError
from rabic_contract.robot import RobotBackend, RobotState, model_hash
from robot_emulator import fr3_model
from robot_emulator.fr3 import FR3_SCENARIO_C_Q0_rad, FR3Emulator
from robot_emulator.scenes import FR3SceneParams

PAPER_POSE = np.array([0, 0, 1.7, -2.35, 0, 2.35, 0.23])
KP_C = np.array([31.2, 9.6, 9.6, 16.8, 16.8, 16.8, 1.15])
KD_C = np.array([1.92, 0.96, 0.96, 0.96, 1.92, 1.92, 0.14])


@pytest.fixture(scope="module")
def free_fr3() -> FR3Emulator:
    return FR3Emulator(no_obstacle=True)


@pytest.fixture(scope="module")
def fr3() -> FR3Emulator:
    return FR3Emulator()


def _as_backend(robot: RobotBackend) -> RobotBackend:
    return robot


def test_meta(fr3: FR3Emulator) -> None:
    meta = _as_backend(fr3).meta
    assert meta.dof == 7
    assert meta.joint_names == fr3_model.JOINT_NAMES
    assert meta.tau_max_Nm == (87.0,) * 4 + (12.0,) * 3
    assert meta.tau_rate_max_Nm_per_s == (1000.0,) * 7
    assert meta.period_ns == 1_000_000
    assert meta.gravity_compensated
    assert meta.model_hash == model_hash(fr3.xml)
    assert meta.scene == "C"
    assert FR3Emulator(no_obstacle=True).meta.model_hash != meta.model_hash
    names = fr3.robot_geom_names()
    assert names
    assert all(n.startswith("fr3_link") for n in names)
    assert isinstance(fr3.model, mujoco.MjModel)
    assert isinstance(fr3.data, mujoco.MjData)


def test_reset_sets_state(free_fr3: FR3Emulator) -> None:
    st = free_fr3.reset()
    np.testing.assert_allclose(st.q_rad, FR3_SCENARIO_C_Q0_rad)
    q0 = np.linspace(-0.5, 0.5, 7) + np.array([0, 0, 0, -1.5, 0, 1.5, 0])
    dq0 = np.full(7, 0.1)
    st = free_fr3.reset(q0, dq0)
    np.testing.assert_allclose(st.q_rad, q0)
    np.testing.assert_allclose(st.dq_rad_per_s, dq0)
    assert st.tick == 0
    assert st.time_s == 0.0
    with pytest.raises(ValueError, match="q0"):
        free_fr3.reset(np.zeros(6))


def test_pose_ee_is_flange_in_base_column_major(free_fr3: FR3Emulator) -> None:
    st = free_fr3.reset(PAPER_POSE)
    m = mujoco.MjModel.from_xml_string(fr3_model.fixed_base_model_xml())
    d = mujoco.MjData(m)
    d.qpos[:] = PAPER_POSE
    mujoco.mj_kinematics(m, d)
    t = st.pose_ee.reshape(4, 4, order="F")
    np.testing.assert_allclose(t[:3, 3], d.site_xpos[0], atol=1e-12)
    np.testing.assert_allclose(t[:3, :3], d.site_xmat[0].reshape(3, 3), atol=1e-12)
    np.testing.assert_array_equal(t[3], [0, 0, 0, 1])


def test_gravity_compensation_holds_the_arm(free_fr3: FR3Emulator) -> None:
    free_fr3.reset(PAPER_POSE)
    st = free_fr3.step(np.zeros(7))
    expected = np.array([0, 3.95, 0, 17.55, 0.56, 1.62, 0])
    np.testing.assert_allclose(st.tau_measured_Nm, expected, atol=0.02, rtol=0.05)
    np.testing.assert_array_equal(st.tau_cmd_Nm, np.zeros(7))
    for _ in range(499):
        st = free_fr3.step(np.zeros(7))
    np.testing.assert_allclose(st.q_rad, PAPER_POSE, atol=1e-3)
    np.testing.assert_array_equal(st.tau_ext_Nm, np.zeros(7))  # free space: exactly zero
    assert st.contact_force_N == 0.0
    assert st.tick == 500
    assert st.time_s == pytest.approx(0.5)


def test_torque_clipped_rate_limited_and_flagged(free_fr3: FR3Emulator) -> None:
    free_fr3.reset(PAPER_POSE)
    tau = np.array([200.0, 0, 0, 0, -50.0, 0, 0])
    st = free_fr3.step(tau)
    assert st.torque_limited
    np.testing.assert_allclose(st.tau_cmd_Nm, [1.0, 0, 0, 0, -1.0, 0, 0])  # 1000 Nm/s
    for _ in range(199):
        st = free_fr3.step(tau)
    np.testing.assert_allclose(st.tau_cmd_Nm, [87.0, 0, 0, 0, -12.0, 0, 0])
    assert st.torque_limited
    q_before = st.q_rad.copy()
    st = free_fr3.step(np.array([86.5, 0, 0, 0, -11.5, 0, 0]))
    assert not st.torque_limited
    # measured torque = applied user torque + gravity at the configuration it was applied in
    np.testing.assert_allclose(st.tau_measured_Nm - st.tau_cmd_Nm, _gravity(q_before), atol=1e-9)


def _gravity(q: np.ndarray) -> np.ndarray:
    m = mujoco.MjModel.from_xml_string(fr3_model.fixed_base_model_xml())
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)  # qvel = 0: the bias force is gravity alone
    return np.asarray(d.qfrc_bias).copy()


def test_no_rate_limit_option() -> None:
    robot = FR3Emulator(no_obstacle=True, tau_rate_max_Nm_per_s=math.inf)
    robot.reset(PAPER_POSE)
    st = robot.step(np.array([200.0, 0, 0, 0, -50.0, 0, 0]))
    np.testing.assert_allclose(st.tau_cmd_Nm, [87.0, 0, 0, 0, -12.0, 0, 0])
    assert st.torque_limited
    assert robot.meta.tau_rate_max_Nm_per_s == (math.inf,) * 7


@pytest.mark.parametrize(
    "bad",
    [np.full(7, np.nan), np.array([0, 0, 0, np.inf, 0, 0, 0.0]), np.zeros(6), np.zeros((7, 1))],
)
def test_bad_command_raises_and_changes_nothing(free_fr3: FR3Emulator, bad: np.ndarray) -> None:
    free_fr3.reset(PAPER_POSE, np.full(7, 0.2))
    for _ in range(5):
        free_fr3.step(np.ones(7))
    before = free_fr3.state().copy()
    qpos = free_fr3.data.qpos.copy()
    with pytest.raises(ValueError, match="tau_Nm"):
        free_fr3.step(bad)
    after = free_fr3.state()
    assert after.tick == before.tick
    np.testing.assert_array_equal(after.q_rad, before.q_rad)
    np.testing.assert_array_equal(after.tau_cmd_Nm, before.tau_cmd_Nm)
    np.testing.assert_array_equal(free_fr3.data.qpos, qpos)
    # the rate limiter still refers to the last good command
    st = free_fr3.step(np.ones(7) * 1.5)
    assert not st.torque_limited


def _run_into_box(robot: FR3Emulator, n: int) -> tuple[list[RobotState], list[dict[str, object]]]:
    """PD from θ1 = −0.26 rad toward −0.6 rad: the wrist runs into the box."""
    q0 = np.array([-0.26, *FR3_SCENARIO_C_Q0_rad[1:]])
    st = robot.reset(q0)
    target = q0.copy()
    target[0] = -0.6
    states, obs = [], []
    for _ in range(n):
        st = robot.step(KP_C * 2 * (target - st.q_rad) - KD_C * 2 * st.dq_rad_per_s)
        states.append(st.copy())
        obs.append(robot.scene_observation())
    return states, obs


def test_tau_ext_sign_pushing_obstacle_with_negative_joint1(fr3: FR3Emulator) -> None:
    states, obs = _run_into_box(fr3, 1500)
    contact = [s for s in states if s.contact_force_N > 0]
    assert contact, "the arm never reached the box"
    first = contact[0]
    assert first.q_rad[0] < -0.28  # box face at θ1 ≈ −0.30 rad
    before = [s for s in states if s.tick < first.tick]
    assert all(np.all(s.tau_ext_Nm == 0) for s in before)
    # robot-on-environment positive: pushing while moving joint 1 negative -> τext1 < 0
    tau1 = np.array([s.tau_ext_Nm[0] for s in contact])
    assert tau1.min() < -1.0
    assert np.mean(tau1 < 0) > 0.9
    assert obs[-1]["box_on_support"] is True
    # the box is the only thing the arm touches here
    assert obs[-1]["box_contact_force_N"] == pytest.approx(states[-1].contact_force_N)
    assert states[-1].contact_force_N > 0
    assert isinstance(obs[-1]["box_tilt_deg"], float)
    assert len(obs[-1]["box_pos_m"]) == 3  # type: ignore[arg-type]


def test_tau_ext_decays_to_exactly_zero_after_contact() -> None:
    """After the contact ends, the filtered tau_ext decays and is then exactly zero, never
    stuck at subnormals (its decay alone would hold ±5e-324 for good: soak n's blank chart)."""
    robot = FR3Emulator()
    states, _ = _run_into_box(robot, 600)
    assert states[-1].contact_force_N > 0
    q_back = np.array([-0.1, *FR3_SCENARIO_C_Q0_rad[1:]])
    st = states[-1]
    after: list[RobotState] = []
    for _ in range(3000):  # PD away from the box, then hold
        st = robot.step(KP_C * 2 * (q_back - st.q_rad) - KD_C * 2 * st.dq_rad_per_s)
        after.append(st.copy())
    free = [i for i, s in enumerate(after) if s.contact_force_N > 0]
    last_contact = free[-1] + 1 if free else 0
    assert last_contact < 1500, "the arm did not leave the box"
    ext = np.array([s.tau_ext_Nm for s in after[last_contact:]])
    tiny = np.finfo(np.float64).tiny
    assert not np.any((ext != 0) & (np.abs(ext) < tiny)), "tau_ext holds subnormal values"
    assert np.abs(ext[0]).max() > 1e-3  # it decays from a contact value
    zero_from = int(np.argmax(np.all(ext == 0, axis=1)))
    assert np.all(ext[zero_from:] == 0) and zero_from > 0
    # 30 Hz first-order filter at 1 kHz: 1e-15 of the contact value 184 steps after the
    # last contact point (MuJoCo keeps touching points a few ten steps after the force is 0)
    assert zero_from <= 400
    assert np.abs(ext[zero_from - 1]).max() < 1e-12


def test_deterministic_repeat(fr3: FR3Emulator) -> None:
    a, _ = _run_into_box(fr3, 400)
    b, _ = _run_into_box(FR3Emulator(), 400)
    for sa, sb in zip(a, b, strict=True):
        np.testing.assert_array_equal(sa.q_rad, sb.q_rad)
        np.testing.assert_array_equal(sa.dq_rad_per_s, sb.dq_rad_per_s)
        np.testing.assert_array_equal(sa.tau_ext_Nm, sb.tau_ext_Nm)
        assert sa.contact_force_N == sb.contact_force_N


def test_brake_stops_a_moving_arm(free_fr3: FR3Emulator) -> None:
    dq0 = np.array([1.0, -0.8, 1.0, 0.8, -2.0, 2.0, 3.0])
    free_fr3.reset(PAPER_POSE, dq0)
    st = free_fr3.state()
    for _ in range(300):
        st = free_fr3.brake()
        assert np.all(np.abs(st.tau_cmd_Nm) <= np.array(fr3_model.TAU_MAX_Nm) + 1e-12)
    assert np.max(np.abs(st.dq_rad_per_s)) < 1e-2
    q_stop = st.q_rad.copy()
    for _ in range(300):
        st = free_fr3.brake()
    np.testing.assert_allclose(st.q_rad, q_stop, atol=2e-3)  # holds against gravity


def test_scene_observation_without_obstacle(free_fr3: FR3Emulator) -> None:
    free_fr3.reset()
    assert free_fr3.scene_observation() == {"contact_force_N": 0.0}


def test_scene_params_are_kept() -> None:
    p = FR3SceneParams(box_mass_kg=3.0)
    robot = FR3Emulator(p)
    box = mujoco.mj_name2id(robot.model, mujoco.mjtObj.mjOBJ_BODY, "obstacle")
    assert robot.model.body_mass[box] == pytest.approx(3.0)
    assert robot.scene_params is p


@pytest.mark.parametrize(
    "kwargs",
    [
        {"tau_ext_cutoff_Hz": 0.0},
        {"brake_gain": 0.5},  # above 2/dof: explicit damping could go unstable
        {"tau_rate_max_Nm_per_s": -1.0},
        {"q_nominal_rad": (0.0,) * 6},
    ],
)
def test_constructor_validates(kwargs: dict[str, float]) -> None:
    with pytest.raises(ParameterError):
        FR3Emulator(no_obstacle=True, **kwargs)  # type: ignore[arg-type]


def test_friction_compensation_scales_frictionloss() -> None:
    full = FR3Emulator(no_obstacle=True)
    half = FR3Emulator(no_obstacle=True, friction_compensation=0.5)
    np.testing.assert_allclose(half.model.dof_frictionloss, 0.5 * np.asarray(full.model.dof_frictionloss))
    with pytest.raises(ParameterError):
        FR3Emulator(no_obstacle=True, friction_compensation=1.5)


def test_gravity_from_the_step_kinematics_equals_a_fresh_computation(fr3: FR3Emulator) -> None:
    # _gravity reuses cinert/cdof of the last mj_step1 instead of recomputing them
    fr3.reset(PAPER_POSE, np.full(7, 0.3))
    for _ in range(50):
        fr3.step(np.ones(7))
    m = fr3.model
    g = mujoco.MjData(m)
    g.qpos[:] = fr3.data.qpos
    mujoco.mj_kinematics(m, g)
    mujoco.mj_comPos(m, g)
    expected = np.zeros(m.nv)
    mujoco.mj_rne(m, g, 0, expected)
    np.testing.assert_array_equal(fr3._gravity(fr3._grav_mask), expected[:7])


def test_state_rows_and_world_base_pose(free_fr3: FR3Emulator) -> None:
    st = free_fr3.reset(PAPER_POSE)
    base = st.q_rad.base
    assert base is not None and base.shape == (5, 7)
    for row, arr in enumerate((st.q_rad, st.dq_rad_per_s, st.tau_cmd_Nm, st.tau_measured_Nm, st.tau_ext_Nm)):
        assert np.shares_memory(arr, base[row])
    # the FR3's link0 is the world frame: the pose is the flange site's own, exactly
    for _ in range(20):
        st = free_fr3.step(np.full(7, 0.5))
    t = st.pose_ee.reshape(4, 4, order="F")
    site = free_fr3.data.site(fr3_model.EE_SITE)
    np.testing.assert_array_equal(t[:3, :3], site.xmat.reshape(3, 3))
    np.testing.assert_array_equal(t[:3, 3], site.xpos)


def test_holding_the_applied_torque_passes_the_state_array_back(free_fr3: FR3Emulator) -> None:
    free_fr3.reset(PAPER_POSE)
    free_fr3.step(np.full(7, 5.0))  # rate-limited to 1 Nm
    st = free_fr3.step(free_fr3.state().tau_cmd_Nm)
    np.testing.assert_array_equal(st.tau_cmd_Nm, np.ones(7))
    assert not st.torque_limited
