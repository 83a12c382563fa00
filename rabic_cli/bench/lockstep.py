"""`rabic bench lockstep`: steps per second in-process and over Zenoh (separate processes)."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from rabic_cli.bench.results import write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic bench lockstep`."""
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run")
    parser.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    parser.add_argument("--verbose", action="store_true")


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic bench lockstep`."""
    return bench(ns.json, ns.seconds, ns.model)


def bench(json_path: str | None, seconds: float, model: str) -> int:
    """Run the model's default scenario for ``seconds`` of simulated time both ways."""
    from rabic_scenarios.catalog import get_scenario
    from rabic_scenarios.lockstep import run_lockstep_pair
    from rabic_scenarios.runner import RunOptions, run_inprocess

    scenario = get_scenario("D" if model == "fr3" else "B.3")
    opts = RunOptions(duration_s=seconds, write_outputs=False)
    m = run_inprocess(scenario, None, opts)
    steps = int(m["steps"])
    with tempfile.TemporaryDirectory(prefix="rabic-lockstep-") as tmp:
        _, _, wall = run_lockstep_pair(scenario, steps, Path(tmp), opts)
    result = {
        "scenario": scenario.name,
        "steps": steps,
        "steps_per_s_inprocess": round(steps / m["wall_s"], 1),
        "steps_per_s_zenoh": round(steps / wall, 1),
        "realtime_factor_inprocess": round(seconds / m["wall_s"], 2),
        "realtime_factor_zenoh": round(seconds / wall, 2),
        "note": "zenoh wall time includes process start-up, discovery and the lease claim",
    }
    write_json(result, json_path)
    return 0
