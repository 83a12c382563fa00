"""`rabic foxglove`: arguments only; the server (foxglove-sdk, MuJoCo) is imported when it runs.

This module is imported by the main parser of every `rabic` command, so it must not
import foxglove, mujoco or viser.
"""

from __future__ import annotations

import argparse

from rabic_contract.errors import RabicError
from rabic_contract.zenoh_config import add_zenoh_arguments, options_from_args
from rabic_foxglove.config import DEFAULT_HOST, DEFAULT_PORT, FoxgloveConfig


class FoxgloveMissing(RabicError, ImportError):
    """foxglove-sdk is not installed."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the Foxglove server's options (and the zenoh options) to ``parser``."""
    parser.add_argument("--robot", help="serve only this robot (default: every robot on the network)")
    parser.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help=f"address to bind (default: {DEFAULT_HOST}; 0.0.0.0 exposes it, see docs/foxglove.md)",
    )
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"WebSocket port (default: {DEFAULT_PORT}; 0 = any free port; the bound one is printed)",
    )
    parser.add_argument(
        "--rate",
        type=float,
        default=50.0,
        metavar="HZ",
        help="how often the Zenoh rings are drained; every monitored state is sent (default: 50)",
    )
    parser.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(parser)


def run(ns: argparse.Namespace) -> int:
    """Serve Foxglove's WebSocket protocol until SIGINT/SIGTERM."""
    try:
        from rabic_foxglove.server import run as run_server
    except ModuleNotFoundError as exc:
        if exc.name != "foxglove" and not str(exc.name).startswith("foxglove."):
            raise
        raise FoxgloveMissing(
            "rabic foxglove needs foxglove-sdk: pip install 'rabic-hil[foxglove]' (or 'foxglove-sdk>=0.30')"
        ) from None
    return run_server(
        FoxgloveConfig(
            robot_id=ns.robot,
            host=ns.host,
            port=ns.port,
            rate_hz=ns.rate,
            zenoh=options_from_args(ns),
        )
    )
