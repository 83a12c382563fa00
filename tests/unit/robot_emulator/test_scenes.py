"""Scene builders: validation, obstacle placement, wheel/caster conventions."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from rabic_contract.errors import ParameterError
from robot_emulator.scenes import (
    FR3SceneParams,
    WMMSceneParams,
    fr3_scene_xml,
    wmm_scene_xml,
)

FR3_POSE_C = [0.38, 1.01, -2.3, -0.51, 2.45, 1.17]


def _robot_obstacle_contact(m: mujoco.MjModel, d: mujoco.MjData) -> str | None:
    box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "obstacle_geom")
    for i in range(d.ncon):
        g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
        if box in (g1, g2):
            other = str(m.geom(g2 if g1 == box else g1).name)
            if other.startswith(("fr3_", "wmm_", "wheel_")):
                return other
    return None


@pytest.mark.parametrize(
    "kwargs",
    [
        {"box_size_m": (0.2, -0.1, 0.2)},
        {"box_mass_kg": 0.0},
        {"box_friction": float("nan")},
        {"pedestal_height_m": -0.1},
        {"box_xy_m": (0.0, 0.05)},
        {"box_solref": (0.0, 1.0)},
    ],
)
def test_fr3_params_validated(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        FR3SceneParams(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"red_box_mass_kg": -1.0},
        {"base_top_z_m": 0.15},
        {"caster_radius_m": 0.2},
        {"red_box_friction": 9.0},
        {"table_xy_m": (float("inf"), 0.0)},
        {"caster_y_m": 0.3},
        {"caster_solref": (0.0, 1.0)},
        {"caster_kind": "omni"},
        {"caster_friction": -0.1},
        {"caster_width_m": 0.0},
        {"red_box_solref": (0.02, -1.0)},
        {"wheel_spring_N_per_m": -1.0},
        {"wheel_preload_N": 0.0},
        {"wheel_travel_m": float("nan")},
    ],
)
def test_wmm_params_validated(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        WMMSceneParams(**kwargs)  # type: ignore[arg-type]


def test_no_obstacle_removes_objects() -> None:
    m = mujoco.MjModel.from_xml_string(fr3_scene_xml(no_obstacle=True))
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "obstacle") == -1
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "support") == -1
    m = mujoco.MjModel.from_xml_string(wmm_scene_xml(WMMSceneParams(no_obstacle=True)))
    for name in ("obstacle", "yellow_box"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name) == -1
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table_top") == -1


def test_fr3_obstacle_is_hit_while_joint1_sweeps_negative() -> None:
    p = FR3SceneParams()
    m = mujoco.MjModel.from_xml_string(fr3_scene_xml(p))
    d = mujoco.MjData(m)
    box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "obstacle")
    assert m.body_mass[box] == pytest.approx(1.766)
    hit_at = None
    for th1 in np.arange(0.40, -0.70, -0.005):  # positive sweep first, then negative
        d.qpos[:7] = [th1, *FR3_POSE_C]
        mujoco.mj_forward(m, d)
        if _robot_obstacle_contact(m, d) is not None:
            hit_at = th1
            break
    assert hit_at is not None
    assert -0.35 <= hit_at <= -0.25


def test_wmm_wheels_and_casters() -> None:
    m = mujoco.MjModel.from_xml_string(wmm_scene_xml())
    for name in ("wheel_right", "wheel_left"):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        np.testing.assert_allclose(m.jnt_axis[j], [0, 1, 0])
    corners = ("front_right", "front_left", "rear_right", "rear_left")
    for tag in corners:
        # default: frictionless swivel casters (spheres) at the four corners
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"wmm_caster_{tag}")
        assert m.geom_condim[g] == 1
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"wmm_caster_{tag}_roll") == -1
    assert m.nu == 9
    mf = mujoco.MjModel.from_xml_string(wmm_scene_xml(WMMSceneParams(caster_kind="fixed_wheel")))
    floor = mujoco.mj_name2id(mf, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    for tag in corners:
        # the option: passive fixed-direction wheels rolling about the base's +y axis
        g = mujoco.mj_name2id(mf, mujoco.mjtObj.mjOBJ_GEOM, f"wmm_caster_{tag}")
        assert mf.geom_condim[g] == 3
        assert mf.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
        j = mujoco.mj_name2id(mf, mujoco.mjtObj.mjOBJ_JOINT, f"wmm_caster_{tag}_roll")
        assert mf.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(mf.jnt_axis[j], [0, 1, 0])
        assert mf.geom_bodyid[g] == mf.jnt_bodyid[j]
        assert mf.geom_priority[g] > mf.geom_priority[floor]  # its friction wins
    assert mf.nu == 9  # the passive hinges have no actuator
    assert m.njnt == mf.njnt - 4
    red = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "obstacle_geom")
    support = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "support")
    # the robot meets the box with robot_box_friction (priority); the box meets the yellow
    # box with the paper's 0.9 through an explicit pair (their automatic contact excluded)
    assert m.geom_friction[red][0] == pytest.approx(0.5)
    assert m.geom_priority[red] > 0
    assert m.npair == 1 and m.nexclude == 1
    assert {int(m.pair_geom1[0]), int(m.pair_geom2[0])} == {red, support}
    assert m.pair_friction[0][0] == pytest.approx(0.9)
    np.testing.assert_allclose(m.pair_solref[0], m.geom_solref[red])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    link0 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "fr3_link0")
    np.testing.assert_allclose(d.xpos[link0], [0, 0, 0.40], atol=1e-12)
    # link0 yawed by −π/2: its x axis points to the base's right
    np.testing.assert_allclose(d.xmat[link0].reshape(3, 3)[:, 0], [0, -1, 0], atol=1e-12)
    red_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "obstacle")
    np.testing.assert_allclose(d.xpos[red_body][2], 0.45 + 0.17 + 0.15, atol=1e-9)
    m2 = mujoco.MjModel.from_xml_string(wmm_scene_xml(WMMSceneParams(caster_y_m=0.0)))
    for name in ("wmm_caster_front", "wmm_caster_rear"):
        assert mujoco.mj_name2id(m2, mujoco.mjtObj.mjOBJ_GEOM, name) >= 0


def _paper_wmm_pose(m: mujoco.MjModel, d: mujoco.MjData, p: WMMSceneParams, t: float) -> None:
    """The robot exactly on the paper's desired trajectory at time t (no slip)."""
    arm = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "fr3_joint1")]
    wheel = 8 * math.sin(0.2 * math.pi * t / 2.5)
    d.qpos[:3] = (p.wheel_radius_m * wheel, 0.0, p.wheel_radius_m)
    d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    d.qpos[arm : arm + 7] = [1.2 * math.sin(0.3 * math.pi * t / 2.5), 0, 1.7, -2.35, 0, 2.35, 0.23]
    mujoco.mj_forward(m, d)


def test_wmm_sweep_strikes_the_box_beside_the_path_on_a_face_along_it() -> None:
    """On the desired trajectory the wrist (link 6/7) meets the red box's inner face first,
    at t ≈ 1.23 s; the box stands beside the base's path, its struck face parallel to it."""
    p = WMMSceneParams()
    m = mujoco.MjModel.from_xml_string(wmm_scene_xml(p))
    d = mujoco.MjData(m)
    for t in np.arange(0.8, 4.2, 0.002):
        _paper_wmm_pose(m, d, p, float(t))
        other = _robot_obstacle_contact(m, d)
        if other is not None:
            assert other.startswith(("fr3_link6", "fr3_link7")), (t, other)
            assert 1.15 <= t <= 1.30
            break
    else:
        pytest.fail("no contact with the red box")
    inner_face_y = p.red_box_xy_m[1] - p.red_box_size_m[1] / 2
    assert inner_face_y > p.base_size_m[1] / 2 + 0.1  # beside the base's path
    assert p.red_box_size_m[2] / 2 + p.red_box_center_m[2] > 0.905  # top above the wrist


def _wheel_floor_normal_N(m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
    f6 = np.zeros(6)
    out = {"wheel_right": 0.0, "wheel_left": 0.0}
    for i in range(d.ncon):
        c = d.contact[i]
        for name in out:
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name + "_geom")
            if g in (c.geom1, c.geom2):
                mujoco.mj_contactForce(m, d, i, f6)
                out[name] += f6[0]
    return out


def test_wmm_drive_wheels_are_sprung_and_carry_the_preload() -> None:
    p = WMMSceneParams(no_obstacle=True)
    m = mujoco.MjModel.from_xml_string(wmm_scene_xml(p))
    for side in ("wheel_right", "wheel_left"):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, side + "_suspension")
        assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE
        np.testing.assert_allclose(m.jnt_axis[j], [0, 0, 1])
        # the wheel hinge rides on the suspension: same body, passive slide, no actuator
        assert m.jnt_bodyid[j] == m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, side)]
    assert m.nu == 9
    d = mujoco.MjData(m)
    for _ in range(1500):  # settle 1.5 s at rest
        mujoco.mj_step(m, d)
    loads = _wheel_floor_normal_N(m, d)
    total_weight = float(np.sum(m.body_mass)) * 9.81
    for side, load in loads.items():
        assert 0.8 * p.wheel_preload_N < load < 1.2 * p.wheel_preload_N, (side, load)
    assert sum(loads.values()) < total_weight  # the casters carry the rest
    rigid = mujoco.MjModel.from_xml_string(
        wmm_scene_xml(WMMSceneParams(no_obstacle=True, wheel_spring_N_per_m=0.0))
    )
    assert mujoco.mj_name2id(rigid, mujoco.mjtObj.mjOBJ_JOINT, "wheel_right_suspension") == -1
    assert rigid.njnt == m.njnt - 2
