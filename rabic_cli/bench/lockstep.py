"""`rabic bench lockstep`: steps per second in-process and over Zenoh (separate processes)."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rabic_cli.bench.results import write_json
from rabic_contract.clock import summarize_us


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
        t_start = time.monotonic_ns()
        robot_log, _, wall = run_lockstep_pair(scenario, steps, Path(tmp), opts)
        with np.load(robot_log) as r:
            wall_ns = r["wall_ns"]
    # state 0 waits for the controller to come up (re-sent every 100 ms); from state 1 on the
    # exchange runs back to back
    startup_s = (int(wall_ns[1]) - t_start) * 1e-9
    exchange_s = (int(wall_ns[-1]) - int(wall_ns[1])) * 1e-9
    per_step_us = np.diff(wall_ns[1:]) * 1e-3
    result = {
        "scenario": scenario.name,
        "steps": steps,
        "steps_per_s_inprocess": round(steps / m["wall_s"], 1),
        "realtime_factor_inprocess": round(seconds / m["wall_s"], 2),
        "steps_per_s_zenoh_after_startup": round((steps - 2) / exchange_s, 1),
        "realtime_factor_zenoh_after_startup": round((steps - 2) * 1e-3 / exchange_s, 2),
        "zenoh_step_us": summarize_us(per_step_us).as_dict(),
        "zenoh_startup_s": round(startup_s, 2),
        "zenoh_total_wall_s": round(wall, 2),
        "note": "start-up: process start, discovery, meta, lease claim, the first state answered",
    }
    write_json(result, json_path)
    return 0
