"""`rabic record --robot ID --out FILE.mcap`: every message of a robot, to MCAP.

The file format and the recorder are :mod:`rabic_recorder.recorder`. Stops on
SIGINT/SIGTERM (the file is then complete) or after ``--duration``; after a SIGKILL the
completed chunks (at most ``--chunk-seconds`` old) stay readable.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rabic_contract.zenoh_config import add_zenoh_arguments, options_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic record`."""
    parser.add_argument("--robot", required=True, help="robot id")
    parser.add_argument("--out", required=True, help="MCAP file to write (FILE.mcap)")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument(
        "--chunk-seconds",
        type=float,
        default=1.0,
        help="close a chunk at least this often: what a SIGKILL can lose (default: 1)",
    )
    parser.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(parser)


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic record`."""
    from rabic_recorder.recorder import RecordConfig, record

    return record(
        RecordConfig(
            robot_id=ns.robot,
            out=Path(ns.out),
            duration_s=ns.duration,
            chunk_s=ns.chunk_seconds,
            zenoh=options_from_args(ns),
        )
    )
