"""Step-time benchmark of the emulators (prints figures; not a test).

Run: ``python -m robot_emulator.benchmark``. Drives each emulator with a joint PD on its
scenario trajectory (so contacts happen) and reports the mean and 99th-percentile wall time
of ``step`` [µs].
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from robot_emulator.fr3 import FR3_SCENARIO_C_Q0_rad, FR3Emulator
from robot_emulator.mujoco_robot import FloatArray, MujocoRobot
from robot_emulator.wmm import WMM_NOMINAL_Q_rad, WMMEmulator


def _fr3_target(t_s: float) -> FloatArray:
    w = 2 * math.pi / 20
    q = np.array(FR3_SCENARIO_C_Q0_rad)
    q[0] = 0.7 * math.sin(w * t_s) * (1 - math.exp(-w * t_s) * (1 + w * t_s))
    return q


def _wmm_target(t_s: float) -> FloatArray:
    q = np.array(WMM_NOMINAL_Q_rad)
    q[0] = q[1] = 8 * math.sin(0.2 * math.pi * t_s / 2.5)
    q[2] = 1.2 * math.sin(0.3 * math.pi * t_s / 2.5)
    return q


def time_steps(
    robot: MujocoRobot,
    target: Callable[[float], FloatArray],
    kp: FloatArray,
    kd: FloatArray,
    n: int,
    t0_s: float = 0.0,
) -> FloatArray:
    """Wall time of ``n`` PD-driven steps [µs], shape (n,)."""
    robot.reset(target(t0_s))
    out = np.empty(n)
    tau = np.zeros(robot.dof)
    for k in range(n):
        st = robot.state()
        q_d = target(t0_s + k * 1e-3)
        np.multiply(kp, q_d - st.q_rad, out=tau)
        tau -= kd * st.dq_rad_per_s
        t = time.perf_counter_ns()
        robot.step(tau)
        out[k] = (time.perf_counter_ns() - t) * 1e-3
    return out


def main() -> None:
    """Print step-time figures for both emulators."""
    fr3 = FR3Emulator()
    kp = np.array([31.2, 9.6, 9.6, 16.8, 16.8, 16.8, 1.15]) * 10
    kd = np.array([1.92, 0.96, 0.96, 0.96, 1.92, 1.92, 0.14]) * 3
    for name, t0 in (("FR3 free sweep", 0.0), ("FR3 through contact", 11.5)):
        us = time_steps(fr3, _fr3_target, kp, kd, 3000, t0)
        print(f"{name:24s} mean {us.mean():6.1f} µs  p99 {np.percentile(us, 99):6.1f} µs")
    wmm = WMMEmulator()
    kp = np.array([60, 60, 480, 600, 480, 480, 420, 480, 28.8], dtype=float)
    kd = np.array([24, 24, 192, 96, 192, 192, 192, 156, 14.4], dtype=float)
    us = time_steps(wmm, _wmm_target, kp, kd, 3000)
    print(f"{'WMM through contact':24s} mean {us.mean():6.1f} µs  p99 {np.percentile(us, 99):6.1f} µs")


if __name__ == "__main__":
    main()
