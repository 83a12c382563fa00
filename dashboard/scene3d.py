"""The robot and its scene for the 3D view: :mod:`rabic_scenarios.scene_model`, which the
Foxglove bridge shares (MuJoCo geoms as meshes, body poses from ``q``, WMM odometry)."""

from __future__ import annotations

from rabic_scenarios.scene_model import (
    BodyVisual,
    DiffDriveOdometry,
    GeomVisual,
    Mesh,
    SceneModel,
    SceneUnavailable,
    box_mesh,
    capsule_mesh,
    cylinder_mesh,
    geom_mesh,
    plane_mesh,
    revolve,
    scene_for_meta,
    sphere_mesh,
)

__all__ = [
    "BodyVisual",
    "DiffDriveOdometry",
    "GeomVisual",
    "Mesh",
    "SceneModel",
    "SceneUnavailable",
    "box_mesh",
    "capsule_mesh",
    "cylinder_mesh",
    "geom_mesh",
    "plane_mesh",
    "revolve",
    "scene_for_meta",
    "sphere_mesh",
]
