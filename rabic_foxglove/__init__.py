"""Foxglove views of rabic-hil, live and recorded.

:mod:`rabic_foxglove.messages` turns rabic's messages and the robot's MuJoCo model into
Foxglove schemas (``foxglove.FrameTransforms`` of every link, a ``foxglove.SceneUpdate`` of
its geometry, ``foxglove.JointStates`` and typed ``rabic.*`` JSON messages);
:mod:`rabic_foxglove.server` serves them live over Foxglove's WebSocket protocol
(`rabic foxglove`); :mod:`rabic_foxglove.recording` writes the same channels into MCAP
files (`rabic record`, the scenario runs' ``log.mcap``). Every module but
:mod:`rabic_foxglove.cli` imports ``foxglove-sdk`` (the ``foxglove`` extra).
"""
