"""`rabic record --robot ID --out FILE.mcap`: every message of a robot, to MCAP.

The file format and the recorder are :mod:`rabic_recorder.recorder`. Stops on
SIGINT/SIGTERM (the file is then complete) or after ``--duration``; after a SIGKILL the
completed chunks (at most ``--chunk-seconds`` old) stay readable.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import logging
from pathlib import Path
from typing import Any

from rabic_contract.errors import ParameterError
from rabic_contract.zenoh_config import add_zenoh_arguments, options_from_args

log = logging.getLogger("rabic.record")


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
    parser.add_argument(
        "--foxglove",
        action="store_true",
        help="also write the Foxglove channels (3D transforms, typed streams); off by default: on a "
        "loaded 2-core machine they can make the recorder fall behind (the rabic channels never skip)",
    )
    parser.add_argument(
        "--foxglove-every",
        type=int,
        default=20,
        metavar="N",
        help="Foxglove channels for every N-th state (default 20: the 50 Hz of monitor; 1: all)",
    )
    parser.add_argument("--verbose", action="store_true")
    parser.add_argument(
        "--normal-priority",
        action="store_true",
        help="run at nice 0 (default: nice -10 where permitted, above a browser, below the loops)",
    )
    add_zenoh_arguments(parser)


def _taps(foxglove: bool, every: int) -> tuple[Any, ...]:
    """The Foxglove channels, when asked for and foxglove-sdk is installed."""
    if not foxglove:
        return ()
    if importlib.util.find_spec("foxglove") is None:
        log.info("foxglove-sdk is not installed: recording without the Foxglove channels")
        return ()
    from rabic_foxglove.recording import RecorderChannels

    if every < 1:
        raise ParameterError("foxglove-every", f"got {every}", "an integer >= 1 (1: every state)")
    return (functools.partial(RecorderChannels, every=every),)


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
            taps=_taps(ns.foxglove, ns.foxglove_every),
            raise_priority=not ns.normal_priority,
        )
    )
