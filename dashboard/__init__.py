"""The live web dashboard of rabic-hil: a viser app in its own process, fed over Zenoh.

It subscribes to a robot's ``telemetry`` and ``health`` and to a decimated view of its
``state`` (a one-slot ring polled at 50 Hz: the 1 kHz stream never reaches Python), keeps
short histories in ring buffers, and pushes plots, health figures and the robot's 3D pose
to the browser at 10-20 Hz. It never runs inside a control loop's process.

Modules: :mod:`dashboard.cli` (arguments; imports nothing heavy), :mod:`dashboard.config`,
:mod:`dashboard.buffers` (ring buffers), :mod:`dashboard.status` (staleness and health
levels, pure), :mod:`dashboard.feed` (Zenoh subscriptions and discovery),
:mod:`dashboard.scene3d` (MuJoCo geoms to meshes and poses), :mod:`dashboard.panels`
(the viser GUI) and :mod:`dashboard.app` (the server and its update loop).
"""
