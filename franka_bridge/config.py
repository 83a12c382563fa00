"""Settings of the FR3 bridge, validated on construction (no pylibfranka, no zenoh here)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from rabic_contract.errors import ParameterError
from rabic_contract.messages import CONSECUTIVE_MISS_LIMIT
from rabic_contract.zenoh_config import ZenohOptions

FR3_DOF = 7
N_WRENCH = 6

REALTIME_AUTO = "auto"
REALTIME_ENFORCE = "enforce"
REALTIME_IGNORE = "ignore"
REALTIME_CONFIGS = (REALTIME_AUTO, REALTIME_ENFORCE, REALTIME_IGNORE)
"""``enforce``: libfranka's ``RealtimeConfig.kEnforce`` or fail; ``ignore``: ``kIgnore``;
``auto``: ``kEnforce`` where the kernel allows it, else ``kIgnore`` with a warning."""

TAU_EXT_ROBOT = "robot"
TAU_EXT_ZERO = "zero"
TAU_EXT_SOURCES = (TAU_EXT_ROBOT, TAU_EXT_ZERO)
"""``robot``: libfranka's ``tau_ext_hat_filtered``; ``zero``: publish zeros (for a robot
whose estimate is unusable: franky-sim 1.0.4 copies ``tau_J``, gravity included, into it)."""

# libfranka's examples (e.g. examples_common / cartesian impedance): lower = upper.
DEFAULT_COLLISION_TORQUE_Nm: tuple[float, ...] = (20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0)
DEFAULT_COLLISION_FORCE_N: tuple[float, ...] = (20.0, 20.0, 20.0, 25.0, 25.0, 25.0)

# Safe stop: tau = -D dq. With the FR3's link-side inertias (~0.3-1.5 kg m^2 on joints 1-4
# including the 0.195 kg m^2 armature, ~0.08-0.15 on joints 5-7) these give velocity time
# constants I/D of ~30-150 ms: the arm is still within a few tenths of a second.
DEFAULT_DAMPING_Nms_per_rad: tuple[float, ...] = (10.0, 10.0, 10.0, 10.0, 4.0, 4.0, 2.0)


def _positive_finite(name: str, values: Sequence[float], n: int) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if len(out) != n or not all(math.isfinite(v) and v > 0 for v in out):
        raise ParameterError(name, f"got {values!r}", f"{n} finite values > 0")
    return out


@dataclass(frozen=True, slots=True)
class CollisionBehavior:
    """libfranka's ``set_collision_behavior`` thresholds.

    Attributes:
        lower_torque_Nm, upper_torque_Nm: joint torque thresholds [Nm], 7 values each;
            above ``lower`` a contact is flagged, above ``upper`` the robot's collision
            reflex stops the motion.
        lower_force_N, upper_force_N: Cartesian wrench thresholds [N, N, N, Nm, Nm, Nm].
    """

    lower_torque_Nm: tuple[float, ...] = DEFAULT_COLLISION_TORQUE_Nm
    upper_torque_Nm: tuple[float, ...] = DEFAULT_COLLISION_TORQUE_Nm
    lower_force_N: tuple[float, ...] = DEFAULT_COLLISION_FORCE_N
    upper_force_N: tuple[float, ...] = DEFAULT_COLLISION_FORCE_N

    def __post_init__(self) -> None:
        lt = _positive_finite("lower_torque_Nm", self.lower_torque_Nm, FR3_DOF)
        ut = _positive_finite("upper_torque_Nm", self.upper_torque_Nm, FR3_DOF)
        lf = _positive_finite("lower_force_N", self.lower_force_N, N_WRENCH)
        uf = _positive_finite("upper_force_N", self.upper_force_N, N_WRENCH)
        for lo_name, lo, hi in (("torque", lt, ut), ("force", lf, uf)):
            bad = [i for i, (a, b) in enumerate(zip(lo, hi, strict=True)) if a > b]
            if bad:
                raise ParameterError(
                    f"lower_{lo_name}",
                    f"above the upper threshold at index {bad}",
                    "lower <= upper (contact is flagged before the collision reflex)",
                )
        object.__setattr__(self, "lower_torque_Nm", lt)
        object.__setattr__(self, "upper_torque_Nm", ut)
        object.__setattr__(self, "lower_force_N", lf)
        object.__setattr__(self, "upper_force_N", uf)


@dataclass(frozen=True, slots=True)
class BridgeConfig:
    """What `rabic bridge franka` was asked to do.

    Attributes:
        robot_ip: the robot's (or franky-sim's) address.
        robot_id: id in the key expressions.
        scene: label served in ``meta.scene`` (``"real"``, ``"franky-sim"``).
        realtime_config: one of :data:`REALTIME_CONFIGS`.
        deadline_us: a command counts when it arrives this long after the state was read
            from libfranka [µs]; later, the last torque is sent and a miss counted. The rest
            of the 1 ms cycle is the margin for the write and the network.
        read_lead_us: after writing, sleep until this long before the next state is due,
            then block in libfranka's read [µs] (pylibfranka holds the interpreter lock while
            it blocks; the sleep lets Zenoh's callbacks run).
        miss_limit: consecutive misses that end the hold and start the safe stop
            (reflex ``communication_constraints_violation``, as the emulator).
        damping_Nms_per_rad: safe-stop damping D in ``tau = -D dq``, 7 values.
        stop_speed_rad_per_s: the safe stop finishes the motion once every joint is slower.
        damp_time_s: ... or after this long at the latest.
        tau_ext_source: one of :data:`TAU_EXT_SOURCES`.
        collision: collision-behaviour thresholds.
        record_file: save every cycle (raw libfranka fields and what was sent) to this .npz.
        record_cycles: capacity of the record (cycles).
        health_every: publish health every this many cycles (100 = 10 Hz).
        rt: real time (SCHED_FIFO 80 on every thread, locked memory, 0 µs CPU latency), where
            permitted; ``--rt``.
        rt_cpus: pin the loop thread to these CPUs.
        zenoh: the session options (the bridge is the hub, like the emulator).
    """

    robot_ip: str
    robot_id: str = "fr3"
    scene: str = "real"
    realtime_config: str = REALTIME_AUTO
    deadline_us: float = 600.0
    read_lead_us: float = 150.0
    miss_limit: int = CONSECUTIVE_MISS_LIMIT
    damping_Nms_per_rad: tuple[float, ...] = DEFAULT_DAMPING_Nms_per_rad
    stop_speed_rad_per_s: float = 0.02
    damp_time_s: float = 1.0
    tau_ext_source: str = TAU_EXT_ROBOT
    collision: CollisionBehavior = field(default_factory=CollisionBehavior)
    record_file: str | None = None
    record_cycles: int = 120_000
    health_every: int = 100
    rt: bool = True
    rt_cpus: frozenset[int] = frozenset()
    zenoh: ZenohOptions = field(default_factory=lambda: ZenohOptions(hub=True))

    def __post_init__(self) -> None:
        if not self.robot_ip:
            raise ParameterError("robot_ip", "is empty", "the robot's IP address or hostname")
        if self.realtime_config not in REALTIME_CONFIGS:
            raise ParameterError(
                "realtime_config", f"got {self.realtime_config!r}", ", ".join(REALTIME_CONFIGS)
            )
        if self.tau_ext_source not in TAU_EXT_SOURCES:
            raise ParameterError("tau_ext_source", f"got {self.tau_ext_source!r}", ", ".join(TAU_EXT_SOURCES))
        if not (math.isfinite(self.deadline_us) and 50.0 <= self.deadline_us <= 950.0):
            raise ParameterError(
                "deadline_us", f"got {self.deadline_us!r}", "50..950 µs (inside the 1 ms cycle)"
            )
        if not (math.isfinite(self.read_lead_us) and 0.0 <= self.read_lead_us <= 1000.0):
            raise ParameterError("read_lead_us", f"got {self.read_lead_us!r}", "0..1000 µs")
        if self.miss_limit < 1:
            raise ParameterError("miss_limit", f"got {self.miss_limit}", "an integer >= 1")
        damping = _positive_finite("damping_Nms_per_rad", self.damping_Nms_per_rad, FR3_DOF)
        object.__setattr__(self, "damping_Nms_per_rad", damping)
        if not (math.isfinite(self.stop_speed_rad_per_s) and self.stop_speed_rad_per_s > 0):
            raise ParameterError("stop_speed_rad_per_s", f"got {self.stop_speed_rad_per_s!r}", "> 0 [rad/s]")
        if not (math.isfinite(self.damp_time_s) and 0.0 < self.damp_time_s <= 10.0):
            raise ParameterError("damp_time_s", f"got {self.damp_time_s!r}", "0 < t <= 10 [s]")
        if self.health_every < 1:
            raise ParameterError("health_every", f"got {self.health_every}", "an integer >= 1")
        if self.record_cycles < 1:
            raise ParameterError("record_cycles", f"got {self.record_cycles}", "an integer >= 1")

    @property
    def deadline_ns(self) -> int:
        """:attr:`deadline_us` [ns]."""
        return int(self.deadline_us * 1000)

    @property
    def read_lead_ns(self) -> int:
        """:attr:`read_lead_us` [ns]."""
        return int(self.read_lead_us * 1000)


def parse_values(text: str, n: int, name: str) -> tuple[float, ...]:
    """``"V"`` (all ``n`` entries) or ``"V1,...,Vn"`` as floats.

    Raises:
        ParameterError: not numbers, or a count other than 1 or ``n``.
    """
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(name, f"got {text!r}", f"one number or {n} comma-separated numbers") from None
    if len(values) == 1:
        return values * n
    if len(values) != n:
        raise ParameterError(name, f"got {len(values)} values", f"one number or {n} comma-separated numbers")
    return values
