"""Factories: the paper's controllers and the emulated robots of a scenario.

The FR3 bridge is not made here: it has its own command (`rabic bridge franka`)."""

from __future__ import annotations

import dataclasses

from controller_service.base import Controller, make_controller
from controller_service.params import ControllerParams, load_params, load_shipped
from controller_service.trajectories import SineTrajectory
from rabic_contract.errors import ParameterError, SchemaMismatch
from robot_emulator.fr3 import FR3Emulator
from robot_emulator.mujoco_robot import MujocoRobot
from robot_emulator.scenes import FR3SceneParams, WMMSceneParams

MODELS = ("fr3", "wmm")


def default_scene(
    model: str, box_mass_kg: float | None = None, no_obstacle: bool = False
) -> FR3SceneParams | WMMSceneParams:
    """The scene parameters of ``model`` with the scenario's box mass (None: the default)."""
    if model == "fr3":
        fr3_scene = FR3SceneParams(no_obstacle=no_obstacle)
        if box_mass_kg is not None:
            fr3_scene = dataclasses.replace(fr3_scene, box_mass_kg=box_mass_kg)
        return fr3_scene
    if model == "wmm":
        wmm_scene = WMMSceneParams(no_obstacle=no_obstacle)
        if box_mass_kg is not None:
            wmm_scene = dataclasses.replace(wmm_scene, red_box_mass_kg=box_mass_kg)
        return wmm_scene
    raise ParameterError("model", f"{model!r} is unknown", ", ".join(MODELS))


def make_backend(
    model: str,
    scene: str = "",
    box_mass_kg: float | None = None,
    no_obstacle: bool = False,
    *,
    robot_id: str | None = None,
    arm_gravity_compensation: bool = True,
    scene_params: FR3SceneParams | WMMSceneParams | None = None,
) -> MujocoRobot:
    """An emulator for ``model`` (``"fr3"`` or ``"wmm"``) with the scene of a scenario.

    ``scene_params`` (of that model) replaces the scene built from ``box_mass_kg`` and
    ``no_obstacle``; ``scene`` is only the scene's label."""
    from robot_emulator.wmm import WMMEmulator

    label = "free" if no_obstacle else (scene or None)
    params = scene_params if scene_params is not None else default_scene(model, box_mass_kg, no_obstacle)
    if model == "fr3":
        if not isinstance(params, FR3SceneParams):
            raise ParameterError("scene_params", f"is a {type(params).__name__}", "FR3SceneParams")
        return FR3Emulator(params, robot_id=robot_id or "fr3", scene_name=label)
    if model == "wmm":
        if not isinstance(params, WMMSceneParams):
            raise ParameterError("scene_params", f"is a {type(params).__name__}", "WMMSceneParams")
        wmm_scene = params
        return WMMEmulator(
            wmm_scene,
            robot_id=robot_id or "wmm",
            scene_name=label,
            arm_gravity_compensation=arm_gravity_compensation,
        )
    raise ParameterError("model", f"{model!r} is unknown", ", ".join(MODELS))


def paper_params(model: str, kind: str) -> ControllerParams:
    """The paper's parameter set for a model and controller kind."""
    if kind not in ("rabic", "pd"):
        raise ParameterError("controller", f"{kind!r} is unknown", "rabic, pd")
    return load_shipped(f"paper_{model}_{kind}")


def build_controllers(
    model: str, trajectory: SineTrajectory, dt_s: float, params_file: str | None, active: str
) -> dict[str, Controller]:
    """RABIC and PD for ``model`` (``params_file`` replaces the active one's parameters)."""
    out: dict[str, Controller] = {}
    for kind in ("rabic", "pd"):
        params = paper_params(model, kind)
        if params_file and kind == active:
            params = load_params(params_file)
            if params.dof != trajectory.dof:
                raise SchemaMismatch(
                    f"the {model} robot has {trajectory.dof} joints, the parameters {params_file} "
                    f"have {params.dof}: use parameters for this robot"
                )
        out[kind] = make_controller(params, trajectory, dt_s)
    return out
