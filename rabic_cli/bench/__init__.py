"""`rabic bench …`: benchmarks that print figures (speed goals live here, not in tests).

One module per benchmark, each with ``add_arguments(parser)`` and ``run(ns) -> int``;
:mod:`.results` computes what several of them report (deadline counters, latency
percentiles through :func:`rabic_contract.clock.summarize_us`, CPU time).
"""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS = (
    ("controller", "rabic_cli.bench.controller", "µs per control step, RABIC and PD, 7 and 9 joints"),
    ("loop", "rabic_cli.bench.loop", "the real closed loop at 1 kHz, separate processes"),
    ("lockstep", "rabic_cli.bench.lockstep", "lock-step steps per second, in-process and over Zenoh"),
    ("soak", "rabic_cli.bench.soak", "a long closed-loop run (+ dashboard, recorder), a row per minute"),
    ("bridge", "rabic_cli.bench.bridge", "the FR3 bridge on franky-sim: over Zenoh vs in the bridge"),
    ("wakeup", "rabic_cli.bench.wakeup", "how late a real-time thread wakes beside user and kernel work"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One subcommand per benchmark."""
    sub = parser.add_subparsers(dest="bench_cmd", required=True)
    for name, module_name, help_text in BENCHMARKS:
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=help_text)
        module.add_arguments(p)
        p.set_defaults(bench_run=module.run)


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic bench …`."""
    result: int = ns.bench_run(ns)
    return result
