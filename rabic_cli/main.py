"""The `rabic` command: each subcommand parses its arguments and calls a `run` function."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from rabic_contract.errors import RabicError

Handler = Callable[[argparse.Namespace], int]


def _scenario_list(ns: argparse.Namespace) -> int:
    from rabic_cli.scenarios import SCENARIOS

    for s in SCENARIOS.values():
        print(f"{s.name:4s} {s.model:3s} {s.controller:5s} {s.box_mass_kg:6.3f} kg "
              f"{s.duration_s:5.1f} s  {s.description}")  # fmt: skip
    return 0


def _scenario_run(ns: argparse.Namespace) -> int:
    from rabic_cli.scenario_cmd import ScenarioRunConfig, run

    return run(
        ScenarioRunConfig(
            name=ns.name,
            out_dir=ns.out,
            no_obstacle=ns.no_obstacle,
            params_file=ns.params,
            duration_s=ns.duration,
            transport=ns.transport,
            write_outputs=not ns.metrics_only,
            zenoh_args=ns,
        )
    )


def _bench_controller(ns: argparse.Namespace) -> int:
    from rabic_cli.bench_controller import run

    return run(ns.json, ns.iterations)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(prog="rabic", description="RABIC hardware-in-the-loop service")
    sub = p.add_subparsers(dest="cmd", required=True)

    sc = sub.add_parser("scenario", help="the paper's scenarios A-D")
    scs = sc.add_subparsers(dest="scmd", required=True)
    scs.add_parser("list", help="list the scenarios").set_defaults(func=_scenario_list)
    run = scs.add_parser("run", help="run a scenario (or 'all') and write DIR/NAME/")
    run.add_argument("name", help="A.1 A.2 A.3 B.1 B.2 B.3 C D, or all")
    run.add_argument("--out", default="runs", help="output directory (default: runs)")
    run.add_argument("--no-obstacle", action="store_true", help="remove the obstacle")
    run.add_argument("--params", help="controller parameter TOML instead of the paper's set")
    run.add_argument("--duration", type=float, help="run length [s] instead of the scenario's")
    run.add_argument("--transport", choices=("inprocess", "zenoh"), default="inprocess")
    run.add_argument("--metrics-only", action="store_true", help="skip plots and the MCAP log")
    run.set_defaults(func=_scenario_run)

    bench = sub.add_parser("bench", help="benchmarks that print figures")
    bs = bench.add_subparsers(dest="bcmd", required=True)
    bc = bs.add_parser("controller", help="µs per control step, RABIC and PD, 7 and 9 joints")
    bc.add_argument("--json", help="write the figures to this file")
    bc.add_argument("--iterations", type=int, default=20000)
    bc.set_defaults(func=_bench_controller)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rabic` console script."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    func: Handler = ns.func
    try:
        return func(ns)
    except RabicError as exc:
        print(f"rabic: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
