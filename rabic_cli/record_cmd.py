"""`rabic record --robot ID --out FILE.mcap`: every message of a robot, to MCAP.

The file format is described in :mod:`rabic_cli.recorder`. Stops on SIGINT/SIGTERM (the
file is then complete) or after ``--duration``; after a SIGKILL the completed chunks (at
most ``--chunk-seconds`` old) stay readable.
"""

from __future__ import annotations

import argparse
import logging
import threading
from dataclasses import dataclass, field
from pathlib import Path

from rabic_contract.errors import ParameterError
from rabic_contract.keys import validate_robot_id
from rabic_contract.proc import run_until_signal
from rabic_contract.zenoh_config import ZenohOptions, add_zenoh_arguments, open_session, options_from_args

log = logging.getLogger("rabic.record")


@dataclass(frozen=True, slots=True)
class RecordConfig:
    """What `rabic record` was asked to do.

    Attributes:
        robot_id: the robot whose keys are recorded.
        out: the MCAP file to write (replaced if it exists).
        duration_s: stop after this long [s]; None: until SIGINT/SIGTERM.
        chunk_s: close and flush a chunk at least this often [s].
        zenoh: how to open the session.
    """

    robot_id: str
    out: Path
    duration_s: float | None = None
    chunk_s: float = 1.0
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)

    def __post_init__(self) -> None:
        validate_robot_id(self.robot_id)
        if self.duration_s is not None and not self.duration_s > 0:
            raise ParameterError("duration", f"got {self.duration_s}", "a time > 0 [s]")
        if not 0.01 <= self.chunk_s <= 60.0:
            raise ParameterError("chunk-seconds", f"got {self.chunk_s}", "0.01 to 60 [s]")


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


def record(cfg: RecordConfig) -> int:
    """Record until a signal or ``duration_s``; returns the exit code."""
    from rabic_cli.recorder import Recorder

    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    with open_session(cfg.zenoh) as session, open(cfg.out, "wb") as fh:
        rec = Recorder(session, cfg.robot_id, fh, chunk_s=cfg.chunk_s)
        timer = None
        if cfg.duration_s is not None:
            timer = threading.Timer(cfg.duration_s, rec.stop)
            timer.daemon = True
            timer.start()

        def announce() -> None:
            if rec.wait_ready(10.0):
                log.info("recording robot %r to %s (Ctrl-C stops)", cfg.robot_id, cfg.out)

        threading.Thread(target=announce, daemon=True).start()
        try:
            stats = run_until_signal(rec.run, rec.stop, name="record")
        finally:
            if timer is not None:
                timer.cancel()
    counts = ", ".join(f"{k} {n}" for k, n in stats.received.items())
    rejected = sum(sum(r.values()) for r in stats.rejected.values())
    log.info(
        "recorded %d messages to %s: %s; %d rejected by the decoders (kept raw); "
        "seq gaps %d; sender restarts %d",
        stats.total,
        cfg.out,
        counts,
        rejected,
        sum(stats.gaps.values()),
        sum(stats.restarts.values()),
    )
    return 0


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic record`."""
    return record(
        RecordConfig(
            robot_id=ns.robot,
            out=Path(ns.out),
            duration_s=ns.duration,
            chunk_s=ns.chunk_seconds,
            zenoh=options_from_args(ns),
        )
    )
