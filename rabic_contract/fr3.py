"""The Franka FR3's joint interface, from Franka's documentation (FR3_DATA.md): joint
names and the position, velocity, torque and torque-rate limits the robot enforces.

Shared by the MuJoCo emulator (:mod:`robot_emulator.fr3_model`) and the real-robot bridge
(:mod:`franka_bridge`), so both serve the same ``meta``; numbers only, no model.
"""

from __future__ import annotations

N_JOINTS = 7
JOINT_NAMES: tuple[str, ...] = tuple(f"fr3_joint{i}" for i in range(1, 8))

Q_MAX_rad: tuple[float, ...] = (2.9007, 1.8361, 2.9007, -0.1169, 2.8763, 4.6216, 3.0508)
Q_MIN_rad: tuple[float, ...] = (-2.9007, -1.8361, -2.9007, -3.0770, -2.8763, 0.4398, -3.0508)
DQ_MAX_rad_per_s: tuple[float, ...] = (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26)
TAU_MAX_Nm: tuple[float, ...] = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
TAU_RATE_MAX_Nm_per_s = 1000.0
