"""`rabic dashboard`: arguments only; the server is imported when it runs.

This module is imported by the main parser of every `rabic` command, so it must not
import viser or mujoco.
"""

from __future__ import annotations

import argparse

from dashboard.config import DEFAULT_HOST, DEFAULT_PORT, DashboardConfig
from rabic_contract.zenoh_config import add_zenoh_arguments, options_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the dashboard's options (and the zenoh options) to ``parser``."""
    parser.add_argument("--robot", help="robot shown first (default: the first one discovered)")
    parser.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help=f"address to bind (default: {DEFAULT_HOST}; 0.0.0.0 exposes it, see docs/dashboard.md)",
    )
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"port (default: {DEFAULT_PORT}; 0 = any free port; the bound one is printed)",
    )
    parser.add_argument(
        "--stale-after",
        type=float,
        default=0.5,
        metavar="SECONDS",
        help="show a stream as stale after this long without a message (default: 0.5)",
    )
    parser.add_argument(
        "--rate",
        type=float,
        default=20.0,
        metavar="HZ",
        help="state sampling and 3D rate; tracking plots at half, other panels at a quarter (default: 20)",
    )
    parser.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(parser)


def config_from_args(ns: argparse.Namespace) -> DashboardConfig:
    """The configuration for parsed arguments.

    Raises:
        ParameterError: an option value is invalid.
    """
    return DashboardConfig(
        robot_id=ns.robot,
        host=ns.host,
        port=ns.port,
        zenoh=options_from_args(ns),
        stale_after_s=ns.stale_after,
        scene_hz=ns.rate,
    )


def run(ns: argparse.Namespace) -> int:
    """Serve the dashboard until SIGINT/SIGTERM."""
    from dashboard.app import run as run_app

    return run_app(config_from_args(ns))
