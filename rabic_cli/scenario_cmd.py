"""`rabic scenario run`: one scenario or all, with summary.md for `all`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from rabic_scenarios.catalog import SCENARIOS, get_scenario
from rabic_scenarios.runner import RunOptions, run_inprocess
from rabic_scenarios.summary import write_summary


@dataclass(frozen=True)
class ScenarioRunConfig:
    """What `rabic scenario run` was asked to do."""

    name: str
    out_dir: str
    no_obstacle: bool = False
    params_file: str | None = None
    duration_s: float | None = None
    transport: str = "inprocess"
    write_outputs: bool = True
    zenoh_argv: tuple[str, ...] = ()


def _run_one(name: str, cfg: ScenarioRunConfig, out: Path) -> dict[str, Any]:
    scenario = get_scenario(name)
    opts = RunOptions(
        no_obstacle=cfg.no_obstacle,
        params_file=cfg.params_file,
        duration_s=cfg.duration_s,
        write_outputs=cfg.write_outputs,
    )
    if cfg.transport == "zenoh":
        from rabic_scenarios.lockstep import run_over_zenoh

        return run_over_zenoh(scenario, out, opts, cfg.zenoh_argv)
    return run_inprocess(scenario, out, opts)


def _line(m: dict[str, Any]) -> str:
    return (
        f"{m['scenario']:4s} {m['controller']:5s} peak {m['peak_contact_force_N']:7.1f} N  "
        f"post {m['post_impact_mean_force_N']:7.1f} N  final {m['final_contact_force_N']:7.1f} N  "
        f"toppled {m['box_toppled']}  wall {m['wall_s']:.2f} s ({m['realtime_factor']}x)"
    )


def run(cfg: ScenarioRunConfig) -> int:
    """Run and print a line per scenario."""
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.name != "all":
        print(_line(_run_one(cfg.name, cfg, out)))
        return 0
    results = []
    for name in tqdm(list(SCENARIOS), desc="scenarios", unit="run"):
        m = _run_one(name, cfg, out)
        results.append(m)
        tqdm.write(_line(m))
    path = write_summary(results, out / "summary.md")
    print(f"wrote {path}")
    return 0
