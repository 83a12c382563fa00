"""Robot backends by model and scenario (the emulators; the FR3 bridge has its own command)."""

from __future__ import annotations

import dataclasses

from rabic_contract.errors import ParameterError
from robot_emulator.fr3 import FR3Emulator
from robot_emulator.mujoco_robot import MujocoRobot
from robot_emulator.scenes import FR3SceneParams, WMMSceneParams

MODELS = ("fr3", "wmm")


def make_backend(
    model: str,
    scene: str = "",
    box_mass_kg: float | None = None,
    no_obstacle: bool = False,
    *,
    robot_id: str | None = None,
    arm_gravity_compensation: bool = True,
) -> MujocoRobot:
    """An emulator for ``model`` (``"fr3"`` or ``"wmm"``) with the scene of a scenario."""
    from robot_emulator.wmm import WMMEmulator

    label = "free" if no_obstacle else (scene or None)
    if model == "fr3":
        fr3_scene = FR3SceneParams(no_obstacle=no_obstacle)
        if box_mass_kg is not None:
            fr3_scene = dataclasses.replace(fr3_scene, box_mass_kg=box_mass_kg)
        return FR3Emulator(fr3_scene, robot_id=robot_id or "fr3", scene_name=label)
    if model == "wmm":
        wmm_scene = WMMSceneParams(no_obstacle=no_obstacle)
        if box_mass_kg is not None:
            wmm_scene = dataclasses.replace(wmm_scene, red_box_mass_kg=box_mass_kg)
        return WMMEmulator(
            wmm_scene,
            robot_id=robot_id or "wmm",
            scene_name=label,
            arm_gravity_compensation=arm_gravity_compensation,
        )
    raise ParameterError("model", f"{model!r} is unknown", ", ".join(MODELS))
