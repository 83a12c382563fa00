"""The `rabic dashboard` arguments and configuration."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from dashboard.cli import add_arguments, config_from_args
from dashboard.config import DashboardConfig
from rabic_cli.main import build_parser
from rabic_contract.errors import ParameterError


def test_cli_module_imports_no_viser_or_mujoco() -> None:
    code = (
        "import sys\n"
        "import dashboard.cli\n"
        "print(','.join(m for m in ('viser', 'mujoco', 'playwright') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_defaults_bind_loopback_port_8080() -> None:
    p = argparse.ArgumentParser()
    add_arguments(p)
    cfg = config_from_args(p.parse_args([]))
    assert (cfg.host, cfg.port, cfg.robot_id) == ("127.0.0.1", 8080, None)
    cfg = config_from_args(p.parse_args(["--robot", "wmm", "--port", "0", "--hub", "tcp/127.0.0.1:9999"]))
    assert (cfg.robot_id, cfg.port, cfg.zenoh.hub_endpoint) == ("wmm", 0, "tcp/127.0.0.1:9999")


def test_dashboard_is_a_rabic_subcommand() -> None:
    ns = build_parser().parse_args(["dashboard", "--robot", "fr3", "--port", "0"])
    assert ns.robot == "fr3" and ns.port == 0 and callable(ns.func)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"port": 70000},
        {"host": ""},
        {"robot_id": "a/b"},
        {"stale_after_s": 0.0},
        {"scene_hz": 100.0},
        {"plot_points": 3},
    ],
)
def test_bad_configuration_is_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        DashboardConfig(**kwargs)  # type: ignore[arg-type]
