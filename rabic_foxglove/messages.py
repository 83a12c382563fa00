"""The robot as Foxglove messages: topics, schemas and the conversion from rabic's messages.

One namespace per robot id (``/{robot}/…`` topics, ``{robot}/…`` frames), the same in the
live server and in recordings:

==========================  ========================  =========================================
topic                       schema                    content
==========================  ========================  =========================================
``/{robot}/transforms``     ``foxglove.FrameTransforms``  every robot body in ``{robot}/world``
``/{robot}/scene``          ``foxglove.SceneUpdate``  the geoms (robot bodies, the scene's boxes)
``/{robot}/joint_states``   ``foxglove.JointStates``  q [rad], dq [rad/s], measured τ [Nm]
``/{robot}/torques``        ``rabic.JointTorques``    commanded, measured and external τ [Nm]
``/{robot}/tracking``       ``rabic.Tracking``        θr−θ, θd−θ [rad], θd, θr, τ (telemetry)
``/{robot}/adaptive``       ``rabic.Adaptive``        φ̂ per joint and term, ψ̂ (RABIC telemetry)
``/{robot}/health``         ``rabic.Health``          deadline health (misses, round trip, reflex)
==========================  ========================  =========================================

The ``foxglove.*`` schemas are the SDK's (protobuf); the ``rabic.*`` ones are JSON with a
JSON schema, so every field plots in Foxglove by name (``/fr3/torques.tau_ext_Nm[0]``).

Time: every message is stamped with the robot's clock (``time_s`` of the state the values
belong to; health: ``tick · period``), in the ``timestamp`` field and as the log time,
so the 3D view, the plots and a recording share one time axis.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    JointState,
    JointStates,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from rabic_contract.keys import validate_robot_id
from rabic_contract.messages import HealthMsg, TelemetryMsg
from rabic_contract.robot import FloatArray, RobotMeta, RobotState
from rabic_scenarios.scene_model import INFINITE_PLANE_HALF_M, BodyVisual, GeomVisual, SceneModel

WORLD = "world"
"""Name of the root frame under the robot's namespace: ``{robot}/world``."""
PLANE_THICKNESS_M = 0.002
"""A MuJoCo plane is drawn as a box this thick [m] (Foxglove has no plane primitive)."""

_N = {"type": "number"}
_I = {"type": "integer"}
_S = {"type": "string"}
_B = {"type": "boolean"}
_A = {"type": "array", "items": {"type": "number"}}
_T = {"type": "object", "properties": {"sec": _I, "nsec": _I}}


def _schema(title: str, fields: dict[str, Any]) -> bytes:
    return json.dumps(
        {"title": title, "type": "object", "properties": {"timestamp": _T, **fields}}, sort_keys=True
    ).encode()


JSON_SCHEMAS: dict[str, bytes] = {
    "rabic.JointTorques": _schema(
        "rabic.JointTorques",
        {
            "tick": _I,
            "time_s": _N,
            "tau_cmd_Nm": _A,
            "tau_measured_Nm": _A,
            "tau_ext_Nm": _A,
            "contact_force_N": _N,
            "torque_limited": _B,
        },
    ),
    "rabic.Tracking": _schema(
        "rabic.Tracking",
        {
            "tick": _I,
            "time_s": _N,
            "controller": _S,
            "params": _S,
            "e_r_rad": _A,
            "e_d_rad": _A,
            "theta_d_rad": _A,
            "theta_r_rad": _A,
            "tau_Nm": _A,
        },
    ),
    "rabic.Adaptive": _schema(
        "rabic.Adaptive",
        {
            "tick": _I,
            "time_s": _N,
            "psi_hat": _A,
            "phi_hat": {
                "type": "array",
                "items": {"type": "object", "properties": {"joint": _S, "terms": _A}},
            },
        },
    ),
    "rabic.Health": _schema(
        "rabic.Health",
        {
            **{k: _I for k in ("tick", "cycles", "misses", "stale", "rejected_total")},
            **{k: _I for k in ("consecutive_misses", "consecutive_misses_max")},
            "miss_rate": _N,
            "success_rate": _N,
            "success_rate_min": _N,
            "success_rate_min_recent": _N,
            "consecutive_misses_max_recent": _I,
            **{f"rtt_{p}_us": _N for p in ("p50", "p90", "p99", "p999", "max")},
            **{f"jitter_{p}_us": _N for p in ("p50", "p99", "max")},
            "reflex": _B,
            "reflex_reason": _S,
            "mode": _S,
            "lease_holder": _S,
        },
    ),
}
"""JSON schemas of the ``rabic.*`` channels, by schema name."""


@dataclass(frozen=True, slots=True)
class RobotTopics:
    """The Foxglove topics and frames of one robot (see the module docstring).

    Attributes:
        robot_id: the robot id (validated).
        transforms, scene, joint_states, torques, tracking, adaptive, health: topics.
        world_frame: the robot's root frame, ``{robot}/world``.
    """

    robot_id: str
    transforms: str
    scene: str
    joint_states: str
    torques: str
    tracking: str
    adaptive: str
    health: str
    world_frame: str

    @classmethod
    def for_robot(cls, robot_id: str) -> RobotTopics:
        """The topics of ``robot_id``.

        Raises:
            ParameterError: invalid robot id.
        """
        validate_robot_id(robot_id)
        t = f"/{robot_id}"
        return cls(
            robot_id=robot_id,
            transforms=f"{t}/transforms",
            scene=f"{t}/scene",
            joint_states=f"{t}/joint_states",
            torques=f"{t}/torques",
            tracking=f"{t}/tracking",
            adaptive=f"{t}/adaptive",
            health=f"{t}/health",
            world_frame=f"{robot_id}/{WORLD}",
        )

    def frame(self, body_name: str) -> str:
        """The frame of a body: ``{robot}/{body}``."""
        return f"{self.robot_id}/{body_name}"

    def json_topics(self) -> dict[str, str]:
        """Topic → schema name of the ``rabic.*`` (JSON) channels."""
        return {
            self.torques: "rabic.JointTorques",
            self.tracking: "rabic.Tracking",
            self.adaptive: "rabic.Adaptive",
            self.health: "rabic.Health",
        }


def seconds_to_ns(t_s: float) -> int:
    """Robot time [s] as a log time [ns] (clamped at 0: MCAP times are unsigned)."""
    return max(0, round(t_s * 1e9))


def timestamp(t_ns: int) -> Timestamp:
    """A Foxglove timestamp of ``t_ns`` [ns]."""
    return Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _finite(values: Any) -> list[float]:
    """A float list, non-finite values as 0 (JSON has neither inf nor nan)."""
    a = np.asarray(values, dtype=np.float64).ravel()
    out: list[float] = np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0).tolist()
    return out


def _present(**fields: Any) -> dict[str, Any]:
    """The fields that are not ``None`` (optional message fields the sender left out)."""
    return {k: v for k, v in fields.items() if v is not None}


# ---------------------------------------------------------------- the 3D scene


def _pose(pos: FloatArray, wxyz: FloatArray) -> Pose:
    return Pose(
        position=Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
        orientation=Quaternion(x=float(wxyz[1]), y=float(wxyz[2]), z=float(wxyz[3]), w=float(wxyz[0])),
    )


def _color(rgba: FloatArray) -> Color:
    return Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _compose(
    parent_pos: FloatArray, parent_wxyz: FloatArray, pos: FloatArray, wxyz: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The pose ``parent ∘ child`` (position [m], quaternion w, x, y, z)."""
    p = np.zeros(3)
    mujoco.mju_rotVecQuat(p, np.asarray(pos, dtype=np.float64), np.asarray(parent_wxyz, dtype=np.float64))
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, np.asarray(parent_wxyz, dtype=np.float64), np.asarray(wxyz, dtype=np.float64))
    return p + parent_pos, q


def _add_geom(model: mujoco.MjModel, g: GeomVisual, pose: Pose, prims: dict[str, list[Any]]) -> None:
    """Append the primitive of one geom: box, sphere, ellipsoid, cylinder and plane as
    primitives; capsules and meshes as triangle lists."""
    t = int(model.geom_type[g.geom_id])
    size = np.asarray(model.geom_size[g.geom_id], dtype=np.float64)
    color = _color(g.rgba)
    k = mujoco.mjtGeom
    if t == k.mjGEOM_BOX:
        prims["cubes"].append(
            CubePrimitive(pose=pose, size=Vector3(x=2 * size[0], y=2 * size[1], z=2 * size[2]), color=color)
        )
    elif t == k.mjGEOM_PLANE:
        hx = size[0] if size[0] > 0 else INFINITE_PLANE_HALF_M
        hy = size[1] if size[1] > 0 else INFINITE_PLANE_HALF_M
        prims["cubes"].append(
            CubePrimitive(pose=pose, size=Vector3(x=2 * hx, y=2 * hy, z=PLANE_THICKNESS_M), color=color)
        )
    elif t in (k.mjGEOM_SPHERE, k.mjGEOM_ELLIPSOID):
        s = size if t == k.mjGEOM_ELLIPSOID else np.full(3, size[0])
        prims["spheres"].append(
            SpherePrimitive(pose=pose, size=Vector3(x=2 * s[0], y=2 * s[1], z=2 * s[2]), color=color)
        )
    elif t == k.mjGEOM_CYLINDER:
        prims["cylinders"].append(
            CylinderPrimitive(
                pose=pose,
                size=Vector3(x=2 * size[0], y=2 * size[0], z=2 * size[1]),
                bottom_scale=1.0,
                top_scale=1.0,
                color=color,
            )
        )
    else:
        v = g.mesh.vertices.astype(np.float64)
        prims["triangles"].append(
            TriangleListPrimitive(
                pose=pose,
                points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in v],
                color=color,
                indices=[int(i) for i in g.mesh.faces.ravel()],
            )
        )


def _entity(scene: SceneModel, topics: RobotTopics, body: BodyVisual, t_ns: int) -> SceneEntity:
    """A body's geoms: in the body's frame for a robot body, in the world frame (at the body's
    initial pose) for a static one."""
    prims: dict[str, list[Any]] = {"cubes": [], "spheres": [], "cylinders": [], "triangles": []}
    if body.robot:
        frame = topics.frame(body.name)
        for g in body.geoms:
            _add_geom(scene.model, g, _pose(g.pos, g.wxyz), prims)
    else:
        frame = topics.world_frame
        bpos, bquat = scene.body_pose(body.body_id)
        for g in body.geoms:
            pos, wxyz = _compose(bpos, bquat, g.pos, g.wxyz)
            _add_geom(scene.model, g, _pose(pos, wxyz), prims)
    return SceneEntity(
        timestamp=timestamp(t_ns),
        frame_id=frame,
        id=f"{topics.robot_id}/{body.name}",
        frame_locked=True,
        cubes=prims["cubes"],
        spheres=prims["spheres"],
        cylinders=prims["cylinders"],
        triangles=prims["triangles"],
    )


def scene_update(scene: SceneModel, topics: RobotTopics, t_ns: int) -> SceneUpdate:
    """The robot's and its scene's geometry, one entity per body (ids ``{robot}/{body}``).

    Robot bodies are frame-locked to their frames (moved by :func:`frame_transforms`); the
    other bodies (the world, the pushed boxes) stay at their initial pose, which is not
    published.
    """
    return SceneUpdate(entities=[_entity(scene, topics, b, t_ns) for b in scene.bodies])


def frame_transforms(scene: SceneModel, topics: RobotTopics, t_ns: int) -> FrameTransforms:
    """The pose of every robot body in ``{robot}/world`` at the last
    :meth:`~rabic_scenarios.scene_model.SceneModel.set_joints`."""
    pos, quat = scene.poses()
    stamp = timestamp(t_ns)
    world = topics.world_frame
    return FrameTransforms(
        transforms=[
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=world,
                child_frame_id=topics.frame(b.name),
                translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                rotation=Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])),
            )
            for b, p, q in zip(scene.moving_bodies, pos, quat, strict=True)
        ]
    )


# ---------------------------------------------------------------- typed streams


def joint_states(meta: RobotMeta, st: RobotState, t_ns: int) -> JointStates:
    """q [rad], dq [rad/s] and the measured torque [Nm] of every joint, by name."""
    q, dq, tau = st.q_rad.tolist(), st.dq_rad_per_s.tolist(), st.tau_measured_Nm.tolist()
    return JointStates(
        timestamp=timestamp(t_ns),
        joints=[
            JointState(name=n, position=q[i], velocity=dq[i], effort=tau[i])
            for i, n in enumerate(meta.joint_names)
        ],
    )


def torques(st: RobotState, t_ns: int) -> dict[str, Any]:
    """``rabic.JointTorques`` of a state (joint order: ``meta.joint_names``, as in
    ``/{robot}/joint_states``)."""
    return {
        "timestamp": _stamp(t_ns),
        "tick": st.tick,
        "time_s": st.time_s,
        "tau_cmd_Nm": _finite(st.tau_cmd_Nm),
        "tau_measured_Nm": _finite(st.tau_measured_Nm),
        "tau_ext_Nm": _finite(st.tau_ext_Nm),
        "contact_force_N": float(st.contact_force_N),
        "torque_limited": bool(st.torque_limited),
    }


def tracking_row(
    tick: int,
    time_s: float,
    controller: str,
    params: str,
    e_r: FloatArray,
    e_d: FloatArray,
    theta_d: FloatArray,
    theta_r: FloatArray,
    tau: FloatArray,
    t_ns: int,
) -> dict[str, Any]:
    """``rabic.Tracking``: ``e_r = θr − θ`` and ``e_d = θd − θ`` [rad], θd, θr [rad], τ [Nm]."""
    return {
        "timestamp": _stamp(t_ns),
        "tick": tick,
        "time_s": time_s,
        "controller": controller,
        "params": params,
        "e_r_rad": _finite(e_r),
        "e_d_rad": _finite(e_d),
        "theta_d_rad": _finite(theta_d),
        "theta_r_rad": _finite(theta_r),
        "tau_Nm": _finite(tau),
    }


def tracking(msg: TelemetryMsg, t_ns: int) -> dict[str, Any]:
    """``rabic.Tracking`` of a telemetry message.

    RABIC sends ``e = θr − θ`` and θr, so ``θd − θ = θd − θr + e``; PD has no impedance
    reference (θr = θd) and sends ``e = θd − θ`` for both.
    """
    e = np.asarray(msg.e_rad)
    theta_d = np.asarray(msg.theta_d_rad)
    if msg.theta_r_rad is not None:
        theta_r = np.asarray(msg.theta_r_rad)
        e_d = theta_d - theta_r + e
    else:
        theta_r, e_d = theta_d, e
    return tracking_row(
        msg.tick, msg.time_s, msg.controller, msg.params_name, e, e_d, theta_d, theta_r, msg.tau_Nm, t_ns
    )


def adaptive(
    joint_names: tuple[str, ...],
    phi_hat: FloatArray,
    psi_hat: FloatArray,
    tick: int,
    time_s: float,
    t_ns: int,
) -> dict[str, Any]:
    """``rabic.Adaptive``: φ̂ (shape (dof, n_terms)) per joint and ψ̂ (shape (dof,))."""
    phi = np.asarray(phi_hat, dtype=np.float64).reshape(len(joint_names), -1)
    return {
        "timestamp": _stamp(t_ns),
        "tick": tick,
        "time_s": time_s,
        "psi_hat": _finite(psi_hat),
        "phi_hat": [{"joint": n, "terms": _finite(row)} for n, row in zip(joint_names, phi, strict=True)],
    }


def health(msg: HealthMsg, t_ns: int) -> dict[str, Any]:
    """``rabic.Health`` of a health message (``miss_rate`` = misses / cycles since start)."""
    rtt, jit = msg.rtt_us, msg.jitter_us
    return {
        "timestamp": _stamp(t_ns),
        "tick": msg.tick,
        "cycles": msg.cycles,
        "misses": msg.misses,
        "stale": msg.stale,
        "rejected_total": msg.rejected_total,
        "consecutive_misses": msg.consecutive_misses,
        "consecutive_misses_max": msg.consecutive_misses_max,
        "miss_rate": msg.misses / msg.cycles if msg.cycles else 0.0,
        "success_rate": msg.success_rate,
        "success_rate_min": msg.success_rate_min,
        **_present(
            success_rate_min_recent=msg.success_rate_min_recent,
            consecutive_misses_max_recent=msg.consecutive_misses_max_recent,
        ),
        "rtt_p50_us": rtt.p50_us,
        "rtt_p90_us": rtt.p90_us,
        "rtt_p99_us": rtt.p99_us,
        "rtt_p999_us": rtt.p999_us,
        "rtt_max_us": rtt.max_us,
        "jitter_p50_us": jit.p50_us,
        "jitter_p99_us": jit.p99_us,
        "jitter_max_us": jit.max_us,
        "reflex": msg.reflex,
        "reflex_reason": msg.reflex_reason,
        "mode": msg.mode,
        "lease_holder": msg.lease_holder,
    }
