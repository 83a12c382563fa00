"""A robot and its scene for display: MuJoCo geoms as triangle meshes, posed from ``q``.

Shared by the viewers (the viser dashboard, the Foxglove bridge and its recordings): viser
has no MJCF loader and no capsule primitive, so every geom becomes a mesh in its body's
frame (capsules, cylinders and spheres as surfaces of revolution, boxes with one quad per
face). A viewer rebuilds the robot's MJCF locally from its ``meta`` (model and scene name,
as the emulator builds it) and poses the bodies by running ``mj_kinematics`` on its own
``MjData`` with the joint positions from ``state``.

The WMM's base pose is not in ``state``: it is estimated by differential-drive odometry
from the two wheel angles (exact without wheel slip; in scenario B.3 it stays within
~2 cm and ~3° of the true pose), starting from the scene's initial pose. Free bodies that
are not part of the robot (the pushed boxes) stay at their initial pose: their pose is not
published either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import RabicError
from rabic_contract.robot import RobotMeta

FloatArray = NDArray[np.float64]

VISIBLE_GEOM_GROUPS = (0, 1, 2)
"""MuJoCo's default viewer shows geom groups 0-2; higher groups are left out."""
INFINITE_PLANE_HALF_M = 5.0
"""Half size of a plane whose MJCF size is 0 ("infinite") [m]."""


class SceneUnavailable(RabicError, LookupError):
    """The robot's model cannot be rebuilt locally (unknown model or scene)."""


@dataclass(frozen=True, slots=True)
class Mesh:
    """A triangle mesh.

    Attributes:
        vertices: positions [m], shape (V, 3), float32.
        faces: vertex indices, counter-clockwise seen from outside, shape (F, 3), uint32.
    """

    vertices: NDArray[np.float32]
    faces: NDArray[np.uint32]

    def volume(self) -> float:
        """Enclosed volume [m^3] (positive for outward-facing triangles of a closed mesh)."""
        v = self.vertices.astype(np.float64)[self.faces]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def revolve(radius: FloatArray, z: FloatArray, segments: int = 24) -> Mesh:
    """Surface of revolution about the z axis of a profile ``(radius_i, z_i)``, top to bottom.

    A profile point with radius 0 is a pole. Repeating a profile point gives a sharp
    edge (separate vertex normals on both sides).

    Args:
        radius: profile radii [m], shape (n,), >= 0.
        z: profile heights [m], shape (n,), from top to bottom.
        segments: vertices per ring, >= 3.
    """
    r = np.asarray(radius, dtype=np.float64)
    zz = np.asarray(z, dtype=np.float64)
    theta = np.arange(segments) * (2.0 * math.pi / segments)
    c, s = np.cos(theta), np.sin(theta)
    vertices = np.stack(
        [np.outer(r, c).ravel(), np.outer(r, s).ravel(), np.repeat(zz, segments)], axis=1
    ).astype(np.float32)
    i = np.arange(len(r) - 1)[:, None] * segments
    k = np.arange(segments)[None, :]
    a = i + k  # ring i, angle k
    b = i + (k + 1) % segments  # ring i, angle k+1
    cc = a + segments  # ring i+1, angle k
    d = b + segments  # ring i+1, angle k+1
    faces = np.concatenate(
        [np.stack([a, cc, d], axis=-1).reshape(-1, 3), np.stack([a, d, b], axis=-1).reshape(-1, 3)]
    ).astype(np.uint32)
    return Mesh(vertices, faces)


def _arc(n: int, start: float, stop: float) -> FloatArray:
    return np.linspace(start, stop, n + 1)


def sphere_mesh(radius_m: float, rings: int = 12, segments: int = 24) -> Mesh:
    """A UV sphere centred at the origin."""
    phi = _arc(rings, 0.0, math.pi)
    return revolve(radius_m * np.sin(phi), radius_m * np.cos(phi), segments)


def capsule_mesh(radius_m: float, half_length_m: float, cap_rings: int = 6, segments: int = 24) -> Mesh:
    """A capsule along z: a cylinder of half length ``half_length_m`` with hemispherical ends."""
    up = _arc(cap_rings, 0.0, math.pi / 2)
    down = _arc(cap_rings, math.pi / 2, math.pi)
    r = np.concatenate([np.sin(up), np.sin(down)]) * radius_m
    z = np.concatenate([half_length_m + radius_m * np.cos(up), -half_length_m + radius_m * np.cos(down)])
    return revolve(r, z, segments)


def cylinder_mesh(radius_m: float, half_length_m: float, segments: int = 24) -> Mesh:
    """A closed cylinder along z with sharp rims."""
    r = np.array([0.0, radius_m, radius_m, radius_m, radius_m, 0.0])
    h = half_length_m
    return revolve(r, np.array([h, h, h, -h, -h, -h]), segments)


def box_mesh(half_sizes_m: FloatArray) -> Mesh:
    """A box centred at the origin with half sizes ``(hx, hy, hz)``, four vertices per face."""
    hx, hy, hz = (float(v) for v in half_sizes_m)
    corners: list[list[tuple[float, float, float]]] = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            quad = []
            for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = [0.0, 0.0, 0.0]
                p[axis] = sign
                p[u] = du * sign  # mirror the winding on the negative face
                p[v] = dv
                quad.append((p[0] * hx, p[1] * hy, p[2] * hz))
            corners.append(quad)
    vertices = np.array(corners, dtype=np.float32).reshape(-1, 3)
    base = np.arange(6)[:, None] * 4
    faces = np.concatenate([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])]).astype(np.uint32)
    return Mesh(vertices, faces)


def plane_mesh(half_x_m: float, half_y_m: float) -> Mesh:
    """A rectangle in the xy plane facing +z (MuJoCo size 0 = infinite: a large one)."""
    hx = half_x_m if half_x_m > 0 else INFINITE_PLANE_HALF_M
    hy = half_y_m if half_y_m > 0 else INFINITE_PLANE_HALF_M
    vertices = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]], dtype=np.float32)
    return Mesh(vertices, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32))


def geom_mesh(model: mujoco.MjModel, geom_id: int) -> Mesh | None:
    """The mesh of one geom in its own frame (None for types without a surface: hfield, sdf)."""
    t = int(model.geom_type[geom_id])
    size = np.asarray(model.geom_size[geom_id], dtype=np.float64)
    g = mujoco.mjtGeom
    if t == g.mjGEOM_SPHERE:
        return sphere_mesh(size[0])
    if t == g.mjGEOM_CAPSULE:
        return capsule_mesh(size[0], size[1])
    if t == g.mjGEOM_CYLINDER:
        return cylinder_mesh(size[0], size[1])
    if t == g.mjGEOM_BOX:
        return box_mesh(size)
    if t == g.mjGEOM_ELLIPSOID:
        m = sphere_mesh(1.0)
        return Mesh((m.vertices * size.astype(np.float32)).astype(np.float32), m.faces)
    if t == g.mjGEOM_PLANE:
        return plane_mesh(size[0], size[1])
    if t == g.mjGEOM_MESH:
        mid = int(model.geom_dataid[geom_id])
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        return Mesh(
            np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float32),
            np.asarray(model.mesh_face[f0 : f0 + nf], dtype=np.uint32),
        )
    return None


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int, prefix: str) -> str:
    name = mujoco.mj_id2name(model, obj, i)
    return name if name else f"{prefix}{i}"


@dataclass(frozen=True, slots=True)
class GeomVisual:
    """One geom to draw.

    Attributes:
        name: geom name (``geom<id>`` if unnamed).
        geom_id: MuJoCo geom id.
        mesh: its mesh in the geom frame.
        pos: geom position in its body frame [m], shape (3,).
        wxyz: geom orientation in its body frame, shape (4,).
        rgba: colour, components in [0, 1], shape (4,).
    """

    name: str
    geom_id: int
    mesh: Mesh
    pos: FloatArray
    wxyz: FloatArray
    rgba: FloatArray


@dataclass(frozen=True, slots=True)
class BodyVisual:
    """A body and its geoms.

    Attributes:
        name: body name (``body<id>`` if unnamed).
        body_id: MuJoCo body id.
        robot: the body belongs to the robot (posed from ``state``); else static.
        geoms: the visible geoms attached to it.
    """

    name: str
    body_id: int
    robot: bool
    geoms: tuple[GeomVisual, ...]


class DiffDriveOdometry:
    """Base pose of a differential-drive robot from its wheel angles (no slip assumed).

    Yaw is path independent, ``yaw = yaw0 + (r / 2b)(ΔθR − ΔθL)``; the position integrates
    each step's travel ``ds = (r/2)(ΔθR + ΔθL)`` along the chord of a constant-curvature
    arc (length ``ds·sinc(Δyaw/2)`` at the mean heading). The first update covers the whole
    path since the start as one arc (exact for a straight or constant-curvature path; the
    dashboard may attach mid-run).
    """

    def __init__(
        self,
        wheel_radius_m: float,
        half_track_m: float,
        origin_xy_m: tuple[float, float],
        yaw0_rad: float,
        wheels0_rad: tuple[float, float],
    ) -> None:
        """Odometry starting at ``origin_xy_m``, heading ``yaw0_rad``, with the wheels at
        ``wheels0_rad`` = (right, left) [rad]."""
        self.r = float(wheel_radius_m)
        self.b = float(half_track_m)
        self.origin = (float(origin_xy_m[0]), float(origin_xy_m[1]))
        self.yaw0 = float(yaw0_rad)
        self.wheels0 = (float(wheels0_rad[0]), float(wheels0_rad[1]))
        self.reset()

    def reset(self) -> None:
        """Back to the start pose (e.g. after ``restart_scenario``)."""
        self.x, self.y = self.origin
        self.yaw = self.yaw0
        self._last = self.wheels0

    def _yaw(self, right: float, left: float) -> float:
        return self.yaw0 + self.r / (2.0 * self.b) * ((right - self.wheels0[0]) - (left - self.wheels0[1]))

    def update(self, right_rad: float, left_rad: float) -> tuple[float, float, float]:
        """Advance to the wheel angles (right, left) [rad]; returns (x [m], y [m], yaw [rad])."""
        d_right = right_rad - self._last[0]
        d_left = left_rad - self._last[1]
        ds = 0.5 * self.r * (d_right + d_left)
        yaw = self._yaw(right_rad, left_rad)
        d_yaw = yaw - self.yaw
        half = 0.5 * d_yaw
        chord = ds * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
        heading = self.yaw + half
        self.x += chord * math.cos(heading)
        self.y += chord * math.sin(heading)
        self.yaw = yaw
        self._last = (right_rad, left_rad)
        return self.x, self.y, self.yaw


def _yaw_wxyz(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


class SceneModel:
    """A robot's MuJoCo scene for display: its bodies' geoms, and body poses from ``q``."""

    def __init__(
        self,
        model: mujoco.MjModel,
        qpos0: FloatArray,
        joint_names: tuple[str, ...],
        robot_geom_ids: tuple[int, ...],
        *,
        odometry: DiffDriveOdometry | None = None,
        base_joint: str | None = None,
        wheel_indices: tuple[int, int] | None = None,
        matches_robot: bool = True,
        label: str = "",
    ) -> None:
        """Set up the display model.

        Args:
            model: the compiled MJCF.
            qpos0: initial ``qpos`` (free bodies at their initial pose), shape (nq,).
            joint_names: the robot's joints in command order (``meta.joint_names``).
            robot_geom_ids: geoms of the robot.
            odometry: base-pose estimator of a mobile base (with ``base_joint`` and the
                ``wheel_indices`` (right, left) into ``q``).
            base_joint: the base's free joint.
            wheel_indices: indices of the right and left wheel in ``q``.
            matches_robot: the local model hashes like the robot's (``meta.model_hash``).
            label: what was rebuilt (for the page).
        """
        self.model = model
        self.data = mujoco.MjData(model)
        self.qpos0 = np.array(qpos0, dtype=np.float64)
        self.matches_robot = matches_robot
        self.label = label
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names]
        missing = [n for n, i in zip(joint_names, ids, strict=True) if i < 0]
        if missing:
            raise SceneUnavailable(f"the local model has no joints {missing}")
        self._qadr = np.array([model.jnt_qposadr[i] for i in ids], dtype=np.intp)
        self.odometry = odometry
        self._wheels = wheel_indices
        self._base_adr = -1
        if odometry is not None and base_joint is not None:
            self._base_adr = int(
                model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, base_joint)]
            )
        self._last_tick = -1
        robot_geoms = set(robot_geom_ids)
        robot_bodies = {int(model.geom_bodyid[g]) for g in robot_geoms}
        bodies: list[BodyVisual] = []
        for b in range(model.nbody):
            geoms = []
            for g in range(int(model.body_geomadr[b]), int(model.body_geomadr[b] + model.body_geomnum[b])):
                if int(model.geom_group[g]) not in VISIBLE_GEOM_GROUPS:
                    continue
                mesh = geom_mesh(model, g)
                if mesh is None:
                    continue
                mat = int(model.geom_matid[g])
                rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
                geoms.append(
                    GeomVisual(
                        name=_name(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom"),
                        geom_id=g,
                        mesh=mesh,
                        pos=np.array(model.geom_pos[g], dtype=np.float64),
                        wxyz=np.array(model.geom_quat[g], dtype=np.float64),
                        rgba=np.array(rgba, dtype=np.float64),
                    )
                )
            if geoms:
                name = "world" if b == 0 else _name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body")
                bodies.append(BodyVisual(name, b, b in robot_bodies, tuple(geoms)))
        self.bodies = tuple(bodies)
        self._moving = np.array([v.body_id for v in bodies if v.robot], dtype=np.intp)
        self.set_joints(self.qpos0[self._qadr])

    @property
    def moving_bodies(self) -> tuple[BodyVisual, ...]:
        """The robot's bodies (posed from ``state``), in the order of :meth:`poses`."""
        return tuple(v for v in self.bodies if v.robot)

    def set_joints(self, q_rad: FloatArray, tick: int | None = None) -> None:
        """Pose the model at joint positions ``q_rad`` (command order, shape (dof,)).

        Args:
            q_rad: joint positions [rad].
            tick: the state's tick; a decrease (scenario restart) resets the odometry.
        """
        d = self.data
        np.copyto(d.qpos, self.qpos0)
        d.qpos[self._qadr] = q_rad
        if tick is not None and tick < self._last_tick and self.odometry is not None:
            self.odometry.reset()
        if tick is not None:
            self._last_tick = tick
        if self.odometry is not None and self._wheels is not None and self._base_adr >= 0:
            x, y, yaw = self.odometry.update(float(q_rad[self._wheels[0]]), float(q_rad[self._wheels[1]]))
            a = self._base_adr
            d.qpos[a] = x
            d.qpos[a + 1] = y
            d.qpos[a + 3 : a + 7] = _yaw_wxyz(yaw)
        mujoco.mj_kinematics(self.model, d)

    def poses(self) -> tuple[FloatArray, FloatArray]:
        """World positions (n, 3) [m] and orientations (n, 4) (w, x, y, z) of
        :attr:`moving_bodies` at the last :meth:`set_joints`."""
        return self.data.xpos[self._moving].copy(), self.data.xquat[self._moving].copy()

    def body_pose(self, body_id: int) -> tuple[FloatArray, FloatArray]:
        """World position and orientation of one body at the last :meth:`set_joints`."""
        return self.data.xpos[body_id].copy(), self.data.xquat[body_id].copy()


def scene_for_meta(meta: RobotMeta) -> SceneModel:
    """Rebuild the robot's scene locally from its ``meta``, as the emulator builds it.

    The scene name picks the scenario (obstacle mass, initial pose); ``free`` (or an
    unknown scene, or a real robot) gives the scene without obstacle. The result says
    whether the local model hashes like the robot's.

    Raises:
        SceneUnavailable: the model is not one the emulators know.
    """
    from rabic_scenarios.catalog import DEFAULT_SCENARIO, SCENARIOS, initial_state
    from rabic_scenarios.factories import MODELS, make_backend

    model_name = "fr3" if meta.model.startswith("fr3") else meta.model
    if model_name not in MODELS:
        raise SceneUnavailable(f"no local model for robot model {meta.model!r} (known: {', '.join(MODELS)})")
    scenario = SCENARIOS.get(meta.scene)
    emulated = meta.model in MODELS
    if scenario is not None and scenario.model == model_name and emulated:
        backend = make_backend(model_name, scenario.name, scenario.box_mass_kg, robot_id=meta.robot_id)
        label = f"{model_name}, scene {scenario.name}"
    elif meta.scene in ("", "free") or not emulated:
        backend = make_backend(model_name, "", None, True, robot_id=meta.robot_id)
        scenario = SCENARIOS[DEFAULT_SCENARIO[model_name]]
        label = f"{model_name}, no obstacle"
    else:
        backend = make_backend(model_name, meta.scene, None, False, robot_id=meta.robot_id)
        scenario = SCENARIOS[DEFAULT_SCENARIO[model_name]]
        label = f"{model_name}, scene {meta.scene}"
    try:
        q0, dq0 = initial_state(scenario)
        backend.reset(q0, dq0)
        kwargs: dict[str, Any] = {}
        if model_name == "wmm":
            from robot_emulator.scenes import BASE_JOINT, WHEEL_JOINTS

            params = backend.scene_params
            if params is not None and all(w in meta.joint_names for w in WHEEL_JOINTS):
                wheels = (meta.joint_names.index(WHEEL_JOINTS[0]), meta.joint_names.index(WHEEL_JOINTS[1]))
                base = backend.scene_observation()
                kwargs = {
                    "odometry": DiffDriveOdometry(
                        params.wheel_radius_m,
                        params.half_track_m,
                        (float(base["base_pos_m"][0]), float(base["base_pos_m"][1])),
                        float(base["base_yaw_rad"]),
                        (float(q0[wheels[0]]), float(q0[wheels[1]])),
                    ),
                    "base_joint": BASE_JOINT,
                    "wheel_indices": wheels,
                }
        return SceneModel(
            backend.model,
            np.array(backend.data.qpos),
            meta.joint_names,
            backend.robot_geom_ids,
            matches_robot=backend.meta.model_hash == meta.model_hash,
            label=label,
            **kwargs,
        )
    finally:
        backend.close()
