"""`rabic replay FILE`: re-publish a `rabic record` recording (:mod:`rabic_recorder.replay`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rabic_contract.zenoh_config import add_zenoh_arguments, options_from_args
from rabic_recorder.replay import KINDS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic replay`."""
    parser.add_argument("file", help="a recording of `rabic record` (FILE.mcap)")
    parser.add_argument("--robot", help="publish under this robot id (default: the recorded one)")
    parser.add_argument(
        "--speed", type=float, default=1.0, help="pace factor: 2 = twice as fast, inf = as fast as possible"
    )
    parser.add_argument(
        "--only",
        default=",".join(KINDS),
        help=f"comma-separated kinds to re-publish (default: {','.join(KINDS)})",
    )
    parser.add_argument(
        "--wait",
        type=float,
        default=10.0,
        help="first wait up to this long for a subscriber [s] (default: 10)",
    )
    parser.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(parser)


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic replay`."""
    from rabic_recorder.replay import ReplayConfig, replay

    return replay(
        ReplayConfig(
            path=Path(ns.file),
            robot_id=ns.robot,
            speed=ns.speed,
            kinds=tuple(x.strip() for x in ns.only.split(",") if x.strip()),
            wait_s=ns.wait,
            zenoh=options_from_args(ns),
        )
    )
