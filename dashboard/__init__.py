"""The live web dashboard of rabic-hil: a viser app in its own process, fed over Zenoh.

It subscribes to a robot's ``telemetry`` and ``health`` and to a decimated view of its
``state`` (a one-slot ring inside Zenoh, sampled at 20 Hz: Python never sees the rest of
the 1 kHz stream), keeps short histories in ring buffers, and pushes the robot's 3D pose
(20 Hz), plots (5-10 Hz) and health figures to the browsers. It never runs inside a
control loop's process.

Modules: :mod:`dashboard.cli` (arguments; imports nothing heavy), :mod:`dashboard.config`,
:mod:`dashboard.buffers` (ring buffers), :mod:`dashboard.status` (staleness and health
levels, pure), :mod:`dashboard.feed` (Zenoh subscriptions and discovery),
:mod:`dashboard.scene3d` (MuJoCo geoms to meshes and poses), :mod:`dashboard.panels`
(the viser GUI) and :mod:`dashboard.app` (the server and its update loop).
"""
