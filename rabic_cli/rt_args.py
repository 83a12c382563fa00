"""The real-time options every loop process takes (``--rt``, ``--cpus``)."""

from __future__ import annotations

import argparse

from rabic_contract.rt import RealtimeConfig, parse_cpus


def add_rt_arguments(parser: argparse.ArgumentParser) -> None:
    """``--rt`` and ``--cpus``."""
    parser.add_argument(
        "--rt", action="store_true", help="SCHED_FIFO, locked memory and the 0 µs CPU latency request"
    )
    parser.add_argument("--cpus", help="pin the process to these CPUs (e.g. 1 or 0,1)")


def rt_from_args(ns: argparse.Namespace) -> RealtimeConfig:
    """The :class:`RealtimeConfig` the options ask for.

    Raises:
        ParameterError: ``--cpus`` is not a list of CPU numbers.
    """
    return RealtimeConfig(enabled=bool(ns.rt), cpus=parse_cpus(ns.cpus))
