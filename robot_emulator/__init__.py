"""MuJoCo emulators of the FR3 and of the wheeled mobile manipulator (WMM).

Both implement :class:`rabic_contract.robot.RobotBackend` with libfranka torque-mode
semantics (torque checks, gravity compensation by the robot, filtered external torque):
:mod:`.fr3` (:class:`~robot_emulator.fr3.FR3Emulator`), :mod:`.wmm`
(:class:`~robot_emulator.wmm.WMMEmulator`), on the shared machinery of :mod:`.mujoco_robot`;
the MJCF comes from :mod:`.fr3_model` and :mod:`.scenes`. The loop that serves a backend
over Zenoh is :mod:`robot_runtime` (shared with the FR3 bridge).

Nothing is imported here: importing a submodule that needs no MuJoCo loads no MuJoCo.
"""
