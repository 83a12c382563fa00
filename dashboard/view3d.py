"""The 3D view: a :class:`~dashboard.scene3d.SceneModel` as viser scene nodes, posed live.

Scene tree: ``/robot/<body>`` frames (posed from ``state`` at ``scene_hz``) holding
``/robot/<body>/<geom>`` meshes at their fixed offsets, and ``/scene/<body>/<geom>`` for
the environment (static). Only the robot's body frames get pose messages, and only when
``q`` changed.
"""

from __future__ import annotations

from typing import Final

import numpy as np
import viser

from dashboard.scene3d import SceneModel

STILL_RAD = 1e-4
"""Joint motion below this [rad] is not re-sent to the browsers (invisible: 0.1 mm at 1 m)."""
MATERIAL: Final = "toon3"
"""Three-tone toon shading: without a GPU (SwiftShader) a frame takes about half as long as
with the PBR ``standard`` material (~120 vs ~250 ms measured on a loaded 2-CPU VM), and
the page's message handling waits for its frames."""
ROBOT_ROOT = "/robot"
SCENE_ROOT = "/scene"


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    r, g, b = (round(255 * float(np.clip(c, 0.0, 1.0))) for c in rgba[:3])
    return (r, g, b)


class SceneView:
    """Scene nodes of one robot's scene."""

    def __init__(self, server: viser.ViserServer, scene: SceneModel) -> None:
        """Add every body frame and geom mesh; set the camera to look at the robot."""
        self.server = server
        self.scene = scene
        self._frames: list[viser.FrameHandle] = []
        self._last_q: np.ndarray | None = None
        self._last_tick = -1
        self._last_pose: tuple[np.ndarray, np.ndarray] | None = None
        api = server.scene
        api.add_grid("/grid", width=6.0, height=6.0, cell_size=0.25, position=(0, 0, 0.001))
        for body in scene.bodies:
            root = ROBOT_ROOT if body.robot else SCENE_ROOT
            pos, quat = scene.body_pose(body.body_id)
            frame = api.add_frame(f"{root}/{body.name}", show_axes=False, position=pos, wxyz=quat)
            if body.robot:
                self._frames.append(frame)
            for g in body.geoms:
                alpha = float(g.rgba[3])
                api.add_mesh_simple(
                    f"{root}/{body.name}/{g.name}",
                    g.mesh.vertices,
                    g.mesh.faces,
                    color=_rgb(g.rgba),
                    opacity=alpha if alpha < 1.0 else None,
                    position=g.pos,
                    wxyz=g.wxyz,
                    cast_shadow=False,  # shadows cost the browser most (software WebGL)
                    receive_shadow=False,
                    material=MATERIAL,
                )
        pos, _ = scene.poses()
        centre = pos.mean(axis=0) if len(pos) else np.zeros(3)
        centre[2] = max(float(centre[2]), 0.3)
        server.initial_camera.look_at = tuple(centre)
        server.initial_camera.position = tuple(centre + np.array([1.2, -1.4, 0.6]))

    def update(self, q_rad: np.ndarray, tick: int) -> bool:
        """Pose the robot at ``q_rad``; returns whether poses were sent.

        Nothing is sent while every joint stays within :data:`STILL_RAD` of the pose last
        shown (a stopped or braked robot costs nothing), unless the scenario restarted.
        """
        last_q = self._last_q
        if (
            last_q is not None
            and tick >= self._last_tick
            and float(np.max(np.abs(last_q - q_rad))) < STILL_RAD
        ):
            return False
        self._last_tick = tick
        self._last_q = np.array(q_rad)
        self.scene.set_joints(q_rad, tick)
        pos, quat = self.scene.poses()
        last = self._last_pose
        with self.server.atomic():
            for i, frame in enumerate(self._frames):
                if (
                    last is not None
                    and np.array_equal(last[0][i], pos[i])
                    and np.array_equal(last[1][i], quat[i])
                ):
                    continue  # e.g. the FR3's base link
                frame.position = pos[i]
                frame.wxyz = quat[i]
        self._last_pose = (pos, quat)
        return True

    def remove(self) -> None:
        """Remove every node of this view (the dashboard shows one robot's scene at a time)."""
        self._frames.clear()
        self.server.scene.reset()
