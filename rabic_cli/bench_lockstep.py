"""`rabic bench lockstep`: steps per second in-process and over Zenoh (separate processes)."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from rabic_scenarios.catalog import get_scenario
from rabic_scenarios.lockstep import run_lockstep_pair
from rabic_scenarios.runner import RunOptions, run_inprocess


def run(json_path: str | None, seconds: float, model: str) -> int:
    """Run the model's default scenario for ``seconds`` of simulated time both ways."""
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
    print(json.dumps(result, indent=2))
    if json_path:
        Path(json_path).write_text(json.dumps(result, indent=2) + "\n")
    return 0
