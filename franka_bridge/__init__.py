"""The real-FR3 bridge: pylibfranka's torque control behind the robot's Zenoh interface.

``rabic bridge franka --robot-ip HOST`` serves exactly the emulator's keys (``state``,
``command``, ``health``, ``meta``, ``control``), so the unchanged controller service runs
on a real FR3 (or on franky-sim, a libfranka-protocol simulator).

Layout: :mod:`~franka_bridge.config` (validated settings), :mod:`~franka_bridge.shaping`
and :mod:`~franka_bridge.supervisor` (pure: the last torque checks and the
hold / damp / stop state machine), :mod:`~franka_bridge.franka_backend` (the only module
that imports pylibfranka, and only when a robot is connected), :mod:`~franka_bridge.bridge`
(the loop, paced by libfranka's 1 kHz cycle), :mod:`~franka_bridge.service` (process
wiring), :mod:`~franka_bridge.cli` and :mod:`~franka_bridge.sim` (a franky-sim launcher).
The robot side of the Zenoh interface is :mod:`robot_runtime`, shared with the emulators;
the bridge imports no MuJoCo. Its benchmark (bridge + Zenoh + controller vs the controller
in the bridge) is `rabic bench bridge` (:mod:`rabic_cli.bench.bridge`).
pylibfranka is an optional extra: ``pip install rabic-hil[franka]``.
"""
