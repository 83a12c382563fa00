"""MuJoCo emulators of the FR3 and of the wheeled mobile manipulator (WMM).

Both implement :class:`rabic_contract.robot.RobotBackend` with libfranka torque-mode
semantics (torque checks, gravity compensation by the robot, filtered external torque).
"""

from robot_emulator.fr3 import FR3Emulator
from robot_emulator.mujoco_robot import MujocoRobot, RobotSpec
from robot_emulator.scenes import FR3SceneParams, WMMSceneParams, fr3_scene_xml, wmm_scene_xml
from robot_emulator.wmm import WMMEmulator

__all__ = [
    "FR3Emulator",
    "FR3SceneParams",
    "MujocoRobot",
    "RobotSpec",
    "WMMEmulator",
    "WMMSceneParams",
    "fr3_scene_xml",
    "wmm_scene_xml",
]
