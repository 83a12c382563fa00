"""MuJoCo geoms to meshes, body poses from q, and the WMM's wheel odometry."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from rabic_scenarios.factories import make_backend
from rabic_scenarios.scene_model import (
    DiffDriveOdometry,
    Mesh,
    SceneModel,
    SceneUnavailable,
    box_mesh,
    capsule_mesh,
    cylinder_mesh,
    geom_mesh,
    plane_mesh,
    scene_for_meta,
    sphere_mesh,
)

TINY = """
<mujoco><worldbody>
  <geom name="floor" type="plane" size="1 1 0.1"/>
  <body name="b1" pos="0 0 0.5">
    <joint name="j1" type="hinge" axis="0 0 1"/>
    <geom name="cap" type="capsule" fromto="0 0 0 0.4 0 0" size="0.05"/>
    <body name="b2" pos="0.4 0 0">
      <joint name="j2" type="hinge" axis="0 1 0"/>
      <geom name="box" type="box" pos="0.1 0 0" size="0.1 0.02 0.03" euler="0.3 0.2 0.1"/>
      <geom name="ell" type="ellipsoid" pos="0.2 0 0" size="0.03 0.02 0.01"/>
      <geom name="cyl" type="cylinder" pos="0 0 0.1" size="0.02 0.05"/>
    </body>
  </body>
</worldbody></mujoco>
"""


def _closed(mesh: Mesh) -> bool:
    """Every edge is shared by exactly two faces, in opposite directions."""
    edges: dict[tuple[int, int], int] = {}
    pos = mesh.vertices.astype(np.float64)
    # merge coincident vertices (poles, seams, sharp rims) before counting edges
    _, ids = np.unique(np.round(pos, 9), axis=0, return_inverse=True)
    for f in ids.reshape(-1)[mesh.faces.reshape(-1)].reshape(-1, 3):
        a, b, c = (int(x) for x in f)
        if len({a, b, c}) < 3:
            continue  # degenerate triangle at a pole
        for e in ((a, b), (b, c), (c, a)):
            edges[e] = edges.get(e, 0) + 1
    return all(edges.get((b, a), 0) == n for (a, b), n in edges.items())


@pytest.mark.parametrize(
    ("mesh", "volume"),
    [
        (
            capsule_mesh(0.1, 0.2, cap_rings=24, segments=96),
            math.pi * 0.1**2 * 0.4 + 4 / 3 * math.pi * 0.1**3,
        ),
        (cylinder_mesh(0.1, 0.2, segments=96), math.pi * 0.1**2 * 0.4),
        (sphere_mesh(0.3, rings=48, segments=96), 4 / 3 * math.pi * 0.3**3),
        (box_mesh(np.array([0.1, 0.2, 0.3])), 8 * 0.1 * 0.2 * 0.3),
    ],
)
def test_primitives_are_closed_outward_and_of_the_right_volume(mesh: Mesh, volume: float) -> None:
    """A positive signed volume means counter-clockwise (outward) faces; the volume error
    of a polygonal approximation with 96 segments is below 0.5 %."""
    assert mesh.vertices.dtype == np.float32 and mesh.faces.dtype == np.uint32
    assert _closed(mesh)
    assert mesh.volume() == pytest.approx(volume, rel=5e-3)


def test_capsule_extent_along_z() -> None:
    m = capsule_mesh(0.05, 0.2)
    assert m.vertices[:, 2].max() == pytest.approx(0.25, abs=1e-6)
    assert m.vertices[:, 2].min() == pytest.approx(-0.25, abs=1e-6)
    assert np.hypot(m.vertices[:, 0], m.vertices[:, 1]).max() == pytest.approx(0.05, abs=1e-6)


def test_plane_faces_up_and_infinite_is_large() -> None:
    m = plane_mesh(0.0, 2.0)
    v = m.vertices.astype(np.float64)[m.faces[0]]
    assert np.cross(v[1] - v[0], v[2] - v[0])[2] > 0
    assert m.vertices[:, 0].max() >= 5.0 and m.vertices[:, 1].max() == pytest.approx(2.0)


def test_every_geom_of_a_model_has_a_mesh_with_its_size() -> None:
    model = mujoco.MjModel.from_xml_string(TINY)
    for g in range(model.ngeom):
        mesh = geom_mesh(model, g)
        assert mesh is not None
    ell = geom_mesh(model, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ell"))
    assert ell is not None
    np.testing.assert_allclose(np.abs(ell.vertices).max(axis=0), [0.03, 0.02, 0.01], atol=1e-6)


def test_posed_geoms_match_mujocos_own_geom_poses() -> None:
    """Body pose (from the SceneModel) composed with the geom's fixed offset = geom_xpos/xmat."""
    model = mujoco.MjModel.from_xml_string(TINY)
    robot = tuple(g for g in range(model.ngeom) if model.geom_bodyid[g] != 0)
    scene = SceneModel(model, np.zeros(model.nq), ("j1", "j2"), robot)
    q = np.array([0.7, -0.4])
    scene.set_joints(q)
    ref = mujoco.MjData(model)
    ref.qpos[:] = q
    mujoco.mj_forward(model, ref)
    for body in scene.bodies:
        p_body, q_body = scene.body_pose(body.body_id)
        r_body = np.zeros(9)
        mujoco.mju_quat2Mat(r_body, q_body)
        for g in body.geoms:
            r_geom = np.zeros(9)
            mujoco.mju_quat2Mat(r_geom, g.wxyz)
            pos = p_body + r_body.reshape(3, 3) @ g.pos
            rot = r_body.reshape(3, 3) @ r_geom.reshape(3, 3)
            np.testing.assert_allclose(pos, ref.geom_xpos[g.geom_id], atol=1e-9)
            np.testing.assert_allclose(rot, ref.geom_xmat[g.geom_id].reshape(3, 3), atol=1e-9)
    assert [b.name for b in scene.moving_bodies] == ["b1", "b2"]
    assert not scene.bodies[0].robot  # the world with the floor


def test_odometry_straight_line_and_turn_in_place() -> None:
    r, b = 0.1, 0.25
    odo = DiffDriveOdometry(r, b, (1.0, 2.0), 0.0, (0.0, 0.0))
    x, y, yaw = odo.update(10.0, 10.0)  # both wheels 10 rad: 1 m straight ahead
    assert (x, y, yaw) == pytest.approx((2.0, 2.0, 0.0))
    odo.reset()
    _, _, yaw = odo.update(1.0, -1.0)  # opposite wheels: turn on the spot
    assert yaw == pytest.approx(r / (2 * b) * 2.0)
    assert (odo.x, odo.y) == pytest.approx((1.0, 2.0))


def test_odometry_arc_is_exact_in_one_or_many_steps() -> None:
    """A constant-curvature path: the chord formula is exact for any step size."""
    r, b = 0.1, 0.25
    one = DiffDriveOdometry(r, b, (0.0, 0.0), 0.3, (0.0, 0.0))
    many = DiffDriveOdometry(r, b, (0.0, 0.0), 0.3, (0.0, 0.0))
    end = one.update(20.0, 12.0)
    for k in range(1, 101):
        many.update(20.0 * k / 100, 12.0 * k / 100)
    assert end == pytest.approx((many.x, many.y, many.yaw), abs=1e-9)
    v, w = r / 2 * (20 + 12), r / (2 * b) * (20 - 12)  # per unit "time"
    radius = v / w
    yaw = 0.3 + w
    assert end[0] == pytest.approx(radius * (math.sin(yaw) - math.sin(0.3)))
    assert end[1] == pytest.approx(-radius * (math.cos(yaw) - math.cos(0.3)))


@pytest.mark.parametrize(
    ("model", "scene", "mass"), [("fr3", "D", 1.766), ("wmm", "B.3", 20.0), ("fr3", "", None)]
)
def test_scene_rebuilt_from_meta_matches_the_emulators_model(
    model: str, scene: str, mass: float | None
) -> None:
    backend = make_backend(model, scene, mass, no_obstacle=not scene)
    meta = backend.meta
    robot_geoms = set(backend.robot_geom_names())
    backend.close()
    rebuilt = scene_for_meta(meta)
    assert rebuilt.matches_robot, rebuilt.label
    shown = {g.name for body in rebuilt.moving_bodies for g in body.geoms}
    assert robot_geoms <= shown
    assert (rebuilt.odometry is not None) == (model == "wmm")


def test_wmm_base_follows_the_wheels() -> None:
    backend = make_backend("wmm", "B.3", 20.0)
    meta = backend.meta
    backend.close()
    scene = scene_for_meta(meta)
    base = next(b for b in scene.bodies if b.name == "wmm_base")
    q = np.array(scene.qpos0[[scene.model.jnt_qposadr[scene.model.joint(n).id] for n in meta.joint_names]])
    scene.set_joints(q, tick=0)
    p0, _ = scene.body_pose(base.body_id)
    q[0] += 5.0
    q[1] += 5.0  # 0.5 m forward
    scene.set_joints(q, tick=1)
    p1, _ = scene.body_pose(base.body_id)
    assert p1[0] - p0[0] == pytest.approx(0.5, abs=1e-6)
    scene.set_joints(q, tick=0)  # tick went back: restart, odometry from the start pose
    p2, _ = scene.body_pose(base.body_id)
    assert p2[0] - p0[0] == pytest.approx(0.5, abs=1e-6)  # the whole path as one straight arc


def test_unknown_model_is_reported() -> None:
    backend = make_backend("fr3", "D", 1.766)
    meta = dataclasses.replace(backend.meta, model="ur5")
    backend.close()
    with pytest.raises(SceneUnavailable, match="ur5"):
        scene_for_meta(meta)
