"""The FR3 MJCF against Franka's published data (FR3_DATA.md)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from rabic_contract.errors import ParameterError
from robot_emulator import fr3_model
from robot_emulator.fr3_model import arm_fragment, fixed_base_model_xml

# Modified DH (Craig) from FR3_DATA.md, written out again here on purpose.
DH = [  # a, d, alpha
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
]
FLANGE_D = 0.107


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _t(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def dh_fk(q: np.ndarray) -> list[np.ndarray]:
    """Frames of links 1..7 and the flange in the base frame (modified DH)."""
    frames = []
    t = np.eye(4)
    for (a, d, alpha), qi in zip(DH, q, strict=True):
        t = t @ _rx(alpha) @ _t(a, 0, 0) @ _rz(qi) @ _t(0, 0, d)
        frames.append(t.copy())
    frames.append(t @ _t(0, 0, FLANGE_D))
    return frames


@pytest.fixture(scope="module")
def arm() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_string(fixed_base_model_xml())
    return m, mujoco.MjData(m)


def test_forward_kinematics_matches_dh(arm: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    m, d = arm
    rng = np.random.default_rng(7)
    lo, hi = np.array(fr3_model.Q_MIN_rad), np.array(fr3_model.Q_MAX_rad)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee")
    for _ in range(10):
        q = rng.uniform(lo, hi)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        frames = dh_fk(q)
        for i in range(1, 8):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"fr3_link{i}")
            np.testing.assert_allclose(d.xpos[b], frames[i - 1][:3, 3], atol=1e-9)
            np.testing.assert_allclose(d.xmat[b].reshape(3, 3), frames[i - 1][:3, :3], atol=1e-9)
        np.testing.assert_allclose(d.site_xpos[site], frames[7][:3, 3], atol=1e-9)
        np.testing.assert_allclose(d.site_xmat[site].reshape(3, 3), frames[7][:3, :3], atol=1e-9)


def test_names_and_counts(arm: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    m, _ = arm
    assert m.nq == m.nv == m.nu == 7
    assert [m.joint(i).name for i in range(7)] == [f"fr3_joint{i}" for i in range(1, 8)]
    assert [m.body(i).name for i in range(1, 9)] == [f"fr3_link{i}" for i in range(8)]
    assert m.opt.timestep == pytest.approx(0.001)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.impratio == pytest.approx(10)
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -9.81])
    assert not mujoco.mj_isSparse(m)


def test_link_inertials_match_table(arm: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    m, _ = arm
    masses = [2.3966, 2.9275, 2.9355, 2.2449, 2.6156, 2.3271, 1.8170, 0.6271]
    np.testing.assert_allclose(m.body_mass[1:], masses, rtol=1e-9)
    assert m.body_mass[1:].sum() == pytest.approx(sum(masses))
    np.testing.assert_allclose(m.body_ipos[1:], fr3_model.LINK_COM_m, atol=1e-9)


def test_joint_parameters(arm: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    m, _ = arm
    np.testing.assert_allclose(m.dof_armature, [0.195] * 4 + [0.074] * 3)
    np.testing.assert_allclose(m.dof_damping, [0.21] * 7)
    np.testing.assert_allclose(m.dof_frictionloss, [1.137] * 4 + [0.763, 0.44, 0.248])
    np.testing.assert_allclose(m.jnt_range[:, 0], fr3_model.Q_MIN_rad)
    np.testing.assert_allclose(m.jnt_range[:, 1], fr3_model.Q_MAX_rad)
    assert np.all(m.actuator_gear[:, 0] == 1)
    assert not np.any(m.actuator_ctrllimited)


def test_gravity_torque_at_paper_pose(arm: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    m, d = arm
    d.qpos[:] = [0, 0, 1.7, -2.35, 0, 2.35, 0.23]
    d.qvel[:] = 0
    mujoco.mj_forward(m, d)
    expected = np.array([0, 3.95, 0, 17.55, 0.56, 1.62, 0])
    # 5 % of each value, at least 0.02 Nm for the entries that are zero.
    np.testing.assert_allclose(d.qfrc_bias, expected, atol=0.02, rtol=0.05)


def test_fragment_rejects_bad_placement() -> None:
    with pytest.raises(ParameterError):
        arm_fragment((0.0, 0.0, float("nan")))
    with pytest.raises(ParameterError):
        arm_fragment((0.0, 0.0, 0.0), float("inf"))


def test_fragment_attaches_at_position_and_yaw() -> None:
    frag = arm_fragment((0.1, -0.2, 0.4), math.pi / 2)
    xml = (
        f"<mujoco>{fr3_model.OPTIONS_XML}<default>{frag.defaults}</default>"
        f"<worldbody>{frag.body}</worldbody><actuator>{frag.actuators}</actuator></mujoco>"
    )
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(d.xpos[1], [0.1, -0.2, 0.4], atol=1e-12)
    np.testing.assert_allclose(d.xmat[1].reshape(3, 3)[:, 0], [0, 1, 0], atol=1e-12)
    # link1 is 0.333 m above link0 whatever the yaw
    np.testing.assert_allclose(d.xpos[2], [0.1, -0.2, 0.733], atol=1e-12)
