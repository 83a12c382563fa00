"""The `rabic` command: a table of subcommands, each a module with ``add_arguments(parser)``
(cheap: no MuJoCo, viser or pylibfranka imported) and ``run(ns) -> int``.

The modules parse arguments into a configuration and call the package that does the
work; this one only builds the parser, sets up logging and maps project errors to exit
code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
from collections.abc import Callable, Sequence
from typing import NoReturn

from rabic_cli.common import setup_logging
from rabic_contract.errors import RabicError
from rabic_contract.proc import exit_code, exit_process

Handler = Callable[[argparse.Namespace], int]

COMMANDS = (
    ("scenario", "rabic_cli.scenario_cmd", "the paper's scenarios A-D"),
    ("sweep", "rabic_cli.sweep_cmd", "the paper's claims over a grid of scenes and gains (local or Ray)"),
    ("emulator", "rabic_cli.emulator_cmd", "a MuJoCo FR3 / WMM behind the robot's Zenoh interface"),
    ("controller", "rabic_cli.controller_cmd", "the controller process (RABIC or PD)"),
    ("up", "rabic_cli.up_cmd", "emulator + controller (+ dashboard) as separate processes"),
    ("dashboard", "dashboard.cli", "the viser web dashboard (its own process)"),
    ("foxglove", "rabic_foxglove.cli", "serve every robot live to Foxglove (WebSocket, foxglove-sdk)"),
    (
        "bridge",
        "rabic_cli.bridge_cmd",
        "real robots (bridge franka --robot-ip HOST [--controller rabic])",
    ),
    ("record", "rabic_cli.record_cmd", "record every message of a robot to an MCAP file"),
    ("replay", "rabic_cli.replay_cmd", "re-publish an MCAP recording at its pace (or faster)"),
    ("inspect", "rabic_cli.inspect_cmd", "what happened in a recording, state by state (misses, trips)"),
    ("router", "rabic_cli.router_cmd", "a Zenoh router for multi-host set-ups"),
    ("bench", "rabic_cli.bench", "benchmarks that print figures"),
)
"""(name, module, help) of every subcommand, in the order ``rabic --help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(prog="rabic", description="RABIC hardware-in-the-loop service")
    sub = p.add_subparsers(dest="cmd", required=True)
    for name, module_name, help_text in COMMANDS:
        module = importlib.import_module(module_name)
        cp = sub.add_parser(name, help=help_text)
        module.add_arguments(cp)
        cp.set_defaults(func=module.run)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rabic` console script."""
    ns = build_parser().parse_args(argv)
    func: Handler = ns.func
    setup_logging(getattr(ns, "verbose", False))
    try:
        return func(ns)
    except RabicError as exc:
        print(f"rabic: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def entry() -> NoReturn:
    """The `rabic` console script (and ``python -m rabic_cli.main``): :func:`main`, ended by
    :func:`rabic_contract.proc.exit_process` (no interpreter teardown for Zenoh's threads to
    abort)."""
    try:
        code = main()
    except SystemExit as exc:  # argparse's errors and --help
        code = exit_code(exc)
    except KeyboardInterrupt:
        code = 130
    except BaseException:  # an unexpected error: its traceback, status 1, as Python would
        traceback.print_exc()
        code = 1
    exit_process(code)


if __name__ == "__main__":
    entry()
