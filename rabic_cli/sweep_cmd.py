"""`rabic sweep PAIRS --set KEY=JSONLIST ... --out DIR`: the paper's claims over a grid."""

from __future__ import annotations

import argparse
import signal


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """PAIRS, the axes, the output and the engine."""
    parser.add_argument(
        "pairs", nargs="?", help="scenarios or PD:RABIC pairs: A.3:B.3, C:D, A.1:B.1,C:D, B.3, or all"
    )
    parser.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=JSONLIST",
        help="an axis: scene.<field>=[...], params.<field>=[...] (params.<field>*=[factors] scales "
        "the paper's value), duration=[s, ...]; arrays as JSON ([[...], [...]])",
    )
    parser.add_argument("--grid", help="TOML grid: pairs = '...' and a [set] table of KEY = [values]")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--engine", choices=("local", "ray"), default="local")
    parser.add_argument(
        "--address", help="Ray cluster: auto, HOST:PORT or ray://HOST:PORT (default: a local Ray)"
    )
    parser.add_argument("--workers", type=int, help="local processes / local Ray CPUs (default: CPU count)")
    parser.add_argument("--resume", action="store_true", help="skip runs already done with the same config")
    parser.add_argument("--metrics-only", action="store_true", help="skip each run's plots and MCAP log")
    parser.add_argument("--verbose", action="store_true")


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic sweep`."""
    from rabic_scenarios.sweep.driver import SweepConfig, run_sweep

    # Ctrl-C or SIGINT stops the sweep and prints how to resume (KeyboardInterrupt in the
    # driver). Python raises it only if SIGINT was not ignored when it started, and a shell
    # starts a script's background jobs (`rabic sweep ... &`) with SIGINT ignored: such a
    # sweep then ran to the end on `kill -INT`, unlike every other rabic command.
    signal.signal(signal.SIGINT, signal.default_int_handler)

    return run_sweep(
        SweepConfig(
            pairs=ns.pairs,
            sets=tuple(ns.sets),
            out_dir=ns.out,
            grid_file=ns.grid,
            engine=ns.engine,
            address=ns.address,
            workers=ns.workers,
            resume=ns.resume,
            metrics_only=ns.metrics_only,
        )
    )
