"""`rabic bridge ...`: arguments only (no pylibfranka import here); `run` builds the config
and calls :func:`franka_bridge.service.run`."""

from __future__ import annotations

import argparse

from franka_bridge.config import (
    DEFAULT_COLLISION_FORCE_N,
    FR3_DOF,
    N_WRENCH,
    REALTIME_AUTO,
    REALTIME_CONFIGS,
    TAU_EXT_ROBOT,
    TAU_EXT_SOURCES,
    BridgeConfig,
    CollisionBehavior,
    DEFAULT_COLLISION_TORQUE_Nm,
    DEFAULT_DAMPING_Nms_per_rad,
    parse_values,
)
from rabic_contract.errors import ParameterError
from rabic_contract.messages import CONSECUTIVE_MISS_LIMIT
from rabic_contract.rt import add_rt_arguments, parse_cpus
from rabic_contract.zenoh_config import add_zenoh_arguments, options_from_args


def _csv(values: tuple[float, ...]) -> str:
    return ",".join(f"{v:g}" for v in values)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The ``bridge`` subcommands (``franka``); returns the ``franka`` parser (the roof adds
    its in-process controller options there)."""
    sub = parser.add_subparsers(dest="bridge_cmd", required=True)
    p = sub.add_parser(
        "franka",
        help="a real FR3 (or franky-sim) through pylibfranka, behind the robot's Zenoh interface",
        description="Run pylibfranka's torque control and serve the emulator's Zenoh interface "
        "(state, command, health, meta, control), so the controller service runs unchanged.",
    )
    p.add_argument("--robot-ip", required=True, help="the robot's address (franky-sim: its loopback address)")
    p.add_argument("--robot", default="fr3", help="robot id in the key expressions (default: fr3)")
    p.add_argument("--scene", default="real", help="meta.scene label (default: real; franky-sim: franky-sim)")
    p.add_argument(
        "--realtime-config",
        choices=REALTIME_CONFIGS,
        default=REALTIME_AUTO,
        help="libfranka's RealtimeConfig: enforce (kEnforce or fail), ignore (kIgnore), auto "
        "(kEnforce where the kernel allows it, else kIgnore with a warning; default)",
    )
    p.add_argument(
        "--deadline-us",
        type=float,
        default=600.0,
        help="a command counts if it arrives this long after the state was read [µs] (default 600)",
    )
    p.add_argument(
        "--miss-limit",
        type=int,
        default=CONSECUTIVE_MISS_LIMIT,
        help=f"consecutive misses (last torque held) before the safe stop (default {CONSECUTIVE_MISS_LIMIT})",
    )
    p.add_argument(
        "--damping",
        default=_csv(DEFAULT_DAMPING_Nms_per_rad),
        help=f"safe-stop damping D [Nm s/rad], 1 or {FR3_DOF} values "
        f"(default {_csv(DEFAULT_DAMPING_Nms_per_rad)})",
    )
    p.add_argument(
        "--stop-speed",
        type=float,
        default=0.02,
        help="the safe stop ends once every joint is slower [rad/s] (default 0.02)",
    )
    p.add_argument("--damp-time", type=float, default=1.0, help="... or after this long [s] (default 1)")
    p.add_argument(
        "--tau-ext",
        choices=TAU_EXT_SOURCES,
        default=TAU_EXT_ROBOT,
        help="external torque published: robot (tau_ext_hat_filtered, default) or zero (franky-sim, "
        "whose tau_ext_hat_filtered is tau_J)",
    )
    torque, force = _csv(DEFAULT_COLLISION_TORQUE_Nm), _csv(DEFAULT_COLLISION_FORCE_N)
    for name, default, what in (
        ("--contact-torque", torque, "lower (contact) joint torque thresholds [Nm]"),
        ("--collision-torque", torque, "upper (reflex) joint torque thresholds [Nm]"),
        ("--contact-force", force, "lower (contact) Cartesian wrench thresholds [N, Nm]"),
        ("--collision-force", force, "upper (reflex) Cartesian wrench thresholds [N, Nm]"),
    ):
        p.add_argument(name, default=default, help=f"{what}, 1 value or all (default {default})")
    p.add_argument("--record", help="save every cycle (libfranka's raw state, what was sent) to this .npz")
    p.add_argument("--record-cycles", type=int, default=120_000, help="record capacity (default 120000)")
    add_rt_arguments(p)
    p.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(p, hub=True)
    return p


def config_from_args(ns: argparse.Namespace) -> BridgeConfig:
    """The bridge configuration from parsed arguments.

    Raises:
        ParameterError: an invalid value (the message says what is allowed).
    """
    collision = CollisionBehavior(
        lower_torque_Nm=parse_values(ns.contact_torque, FR3_DOF, "contact_torque"),
        upper_torque_Nm=parse_values(ns.collision_torque, FR3_DOF, "collision_torque"),
        lower_force_N=parse_values(ns.contact_force, N_WRENCH, "contact_force"),
        upper_force_N=parse_values(ns.collision_force, N_WRENCH, "collision_force"),
    )
    return BridgeConfig(
        robot_ip=ns.robot_ip,
        robot_id=ns.robot,
        scene=ns.scene,
        realtime_config=ns.realtime_config,
        deadline_us=ns.deadline_us,
        miss_limit=ns.miss_limit,
        damping_Nms_per_rad=parse_values(ns.damping, FR3_DOF, "damping"),
        stop_speed_rad_per_s=ns.stop_speed,
        damp_time_s=ns.damp_time,
        tau_ext_source=ns.tau_ext,
        collision=collision,
        record_file=ns.record,
        record_cycles=ns.record_cycles,
        rt=ns.rt,
        rt_cpus=parse_cpus(ns.cpus),
        zenoh=options_from_args(ns),
    )


def run(ns: argparse.Namespace) -> int:
    """Run the chosen bridge."""
    if ns.bridge_cmd == "franka":
        from franka_bridge.service import run as run_franka

        return run_franka(config_from_args(ns))
    raise ParameterError("bridge", f"{ns.bridge_cmd!r} is unknown", "franka")
