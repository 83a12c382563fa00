"""Bridge settings, the `rabic bridge franka` arguments, and the optional pylibfranka."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from franka_bridge.cli import add_arguments, config_from_args
from franka_bridge.config import (
    BridgeConfig,
    CollisionBehavior,
    DEFAULT_COLLISION_TORQUE_Nm,
    parse_values,
)
from franka_bridge.franka_backend import FrankaRobot, error_names, fr3_meta
from rabic_contract.errors import ParameterError


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(["franka", *argv])


def test_defaults_are_the_emulator_interface_on_the_hub() -> None:
    cfg = config_from_args(_parse("--robot-ip", "172.16.0.2"))
    assert cfg.robot_ip == "172.16.0.2" and cfg.robot_id == "fr3" and cfg.scene == "real"
    assert cfg.realtime_config == "auto" and cfg.miss_limit == 20 and cfg.tau_ext_source == "robot"
    assert cfg.zenoh.hub and cfg.collision.upper_torque_Nm == DEFAULT_COLLISION_TORQUE_Nm
    assert cfg.deadline_ns == 600_000


def test_every_option_reaches_the_config() -> None:
    ns = _parse(
        "--robot-ip", "127.0.0.9", "--robot", "fr3-lab", "--scene", "franky-sim",
        "--realtime-config", "ignore", "--deadline-us", "800", "--miss-limit", "50",
        "--damping", "5", "--stop-speed", "0.05", "--damp-time", "0.5", "--tau-ext", "zero",
        "--contact-torque", "10", "--collision-torque", "40,40,40,40,20,20,20",
        "--contact-force", "30", "--collision-force", "50", "--record", "r.npz",
        "--record-cycles", "10", "--hub", "tcp/127.0.0.1:9999",
    )  # fmt: skip
    cfg = config_from_args(ns)
    assert (cfg.robot_id, cfg.scene, cfg.realtime_config) == ("fr3-lab", "franky-sim", "ignore")
    assert (cfg.deadline_us, cfg.miss_limit, cfg.tau_ext_source) == (800.0, 50, "zero")
    assert cfg.damping_Nms_per_rad == (5.0,) * 7 and cfg.damp_time_s == 0.5
    assert cfg.collision.lower_torque_Nm == (10.0,) * 7
    assert cfg.collision.upper_torque_Nm == (40.0,) * 4 + (20.0,) * 3
    assert cfg.collision.upper_force_N == (50.0,) * 6
    assert (cfg.record_file, cfg.record_cycles) == ("r.npz", 10)
    assert cfg.zenoh.hub_endpoint == "tcp/127.0.0.1:9999"


def test_robot_ip_is_required() -> None:
    with pytest.raises(SystemExit):
        _parse()


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("robot_ip", {"robot_ip": ""}),
        ("realtime_config", {"realtime_config": "always"}),
        ("tau_ext_source", {"tau_ext_source": "model"}),
        ("deadline_us", {"deadline_us": 1500.0}),
        ("deadline_us", {"deadline_us": float("nan")}),
        ("miss_limit", {"miss_limit": 0}),
        ("damping_Nms_per_rad", {"damping_Nms_per_rad": (1.0,) * 6}),
        ("damping_Nms_per_rad", {"damping_Nms_per_rad": (0.0,) * 7}),
        ("damp_time_s", {"damp_time_s": 0.0}),
        ("stop_speed_rad_per_s", {"stop_speed_rad_per_s": -1.0}),
    ],
)
def test_invalid_values_say_what_is_allowed(field: str, kwargs: dict[str, object]) -> None:
    args: dict[str, object] = {"robot_ip": "127.0.0.1", **kwargs}
    with pytest.raises(ParameterError, match=f"^{field}.*allowed") as info:
        BridgeConfig(**args)  # type: ignore[arg-type]
    assert info.value.field == field


def test_collision_thresholds_lower_must_not_exceed_upper() -> None:
    with pytest.raises(ParameterError, match="lower_torque"):
        CollisionBehavior(lower_torque_Nm=(50.0,) * 7, upper_torque_Nm=(40.0,) * 7)
    with pytest.raises(ParameterError, match="upper_force_N"):
        CollisionBehavior(upper_force_N=(1.0,) * 5)


def test_parse_values() -> None:
    assert parse_values("2", 3, "x") == (2.0, 2.0, 2.0)
    assert parse_values("1,2,3", 3, "x") == (1.0, 2.0, 3.0)
    with pytest.raises(ParameterError, match="one number or 3"):
        parse_values("1,2", 3, "x")
    with pytest.raises(ParameterError, match="one number or 3"):
        parse_values("a", 3, "x")


def test_meta_is_an_fr3_so_the_controller_picks_the_fr3_trajectories() -> None:
    meta = fr3_meta("fr3", "franky-sim")
    assert meta.model == "fr3" and meta.dof == 7 and meta.scene == "franky-sim"
    assert meta.tau_max_Nm == (87.0,) * 4 + (12.0,) * 3
    assert meta.tau_rate_max_Nm_per_s == (1000.0,) * 7
    assert meta.gravity_compensated and meta.period_ns == 1_000_000
    assert meta.joint_names == tuple(f"fr3_joint{i}" for i in range(1, 8))


def test_error_names_of_libfranka_errors() -> None:
    assert error_names("[]") == ""
    assert error_names('["joint_velocity_violation", "cartesian_reflex"]') == (
        "joint_velocity_violation,cartesian_reflex"
    )
    assert error_names("communication_constraints_violation") == "communication_constraints_violation"


def test_nothing_imports_pylibfranka_unless_a_robot_is_connected() -> None:
    code = (
        "import sys\n"
        "import franka_bridge, franka_bridge.cli, franka_bridge.bridge, franka_bridge.service\n"
        "import franka_bridge.franka_backend, franka_bridge.sim, rabic_cli.bench.bridge\n"
        "import rabic_cli.main\n"
        "rabic_cli.main.build_parser()\n"
        "assert 'pylibfranka' not in sys.modules, 'pylibfranka imported'\n"
        "assert 'franky_sim' not in sys.modules, 'franky_sim imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_the_bridge_says_how_to_install_pylibfranka_when_missing(tmp_path: object) -> None:
    code = (
        "import sys\n"
        "sys.modules['pylibfranka'] = None  # as if not installed\n"
        "from franka_bridge.franka_backend import FrankaMissing, import_pylibfranka\n"
        "try:\n"
        "    import_pylibfranka()\n"
        "except FrankaMissing as exc:\n"
        "    assert 'rabic-hil[franka]' in str(exc), exc\n"
        "    assert isinstance(exc, ImportError)\n"
        "else:\n"
        "    raise AssertionError('no error')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_fault_reasons_come_from_libfranka_messages() -> None:
    robot = object.__new__(FrankaRobot)  # no connection: only the message parsing
    robot.raw = None
    msg = 'libfranka: Move command aborted: motion aborted by reflex! ["joint_velocity_violation"]'
    assert robot._fault(RuntimeError(msg)).reason == "joint_velocity_violation"
    assert robot._fault(RuntimeError("libfranka: motion aborted")).reason == "RuntimeError"
