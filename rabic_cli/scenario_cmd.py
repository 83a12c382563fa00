"""`rabic scenario list|run`: the paper's scenarios; `run all` also writes summary.md."""

from __future__ import annotations

import argparse
import importlib.util
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rabic_contract.zenoh_config import add_zenoh_arguments, zenoh_argv

log = logging.getLogger("rabic.scenario")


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
    foxglove: bool = True
    zenoh_argv: tuple[str, ...] = ()
    sets: tuple[str, ...] = ()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``list`` and ``run``."""
    sub = parser.add_subparsers(dest="scenario_cmd", required=True)
    sub.add_parser("list", help="list the scenarios").set_defaults(scenario_run=run_list)
    run_p = sub.add_parser("run", help="run a scenario (or 'all') and write DIR/NAME/")
    run_p.add_argument("name", help="A.1 A.2 A.3 B.1 B.2 B.3 C D, or all")
    run_p.add_argument("--out", default="runs", help="output directory (default: runs)")
    run_p.add_argument("--no-obstacle", action="store_true", help="remove the obstacle")
    run_p.add_argument("--params", help="controller parameter TOML instead of the paper's set")
    run_p.add_argument("--duration", type=float, help="run length [s] instead of the scenario's")
    run_p.add_argument("--transport", choices=("inprocess", "zenoh"), default="inprocess")
    run_p.add_argument("--metrics-only", action="store_true", help="skip plots and the MCAP log")
    run_p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="override scene.<field>, params.<field> (params.<field>*=FACTOR scales) or duration, "
        "as in `rabic sweep` but one value: scene.red_box_mass_kg=5",
    )
    run_p.add_argument(
        "--no-foxglove",
        action="store_true",
        help="leave the Foxglove channels (3D transforms, typed streams) out of log.mcap",
    )
    run_p.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(run_p)
    run_p.set_defaults(scenario_run=run_scenarios)


def run_list(ns: argparse.Namespace) -> int:
    """Print the catalogue."""
    from rabic_scenarios.catalog import SCENARIOS

    del ns
    for s in SCENARIOS.values():
        print(
            f"{s.name:4s} {s.model:3s} {s.controller:5s} {s.box_mass_kg:6.3f} kg "
            f"{s.duration_s:5.1f} s  {s.description}"
        )
    return 0


def run_scenarios(ns: argparse.Namespace) -> int:
    """Entry point of `rabic scenario run`."""
    return run_scenarios_of(
        ScenarioRunConfig(
            name=ns.name,
            out_dir=ns.out,
            no_obstacle=ns.no_obstacle,
            params_file=ns.params,
            duration_s=ns.duration,
            transport=ns.transport,
            write_outputs=not ns.metrics_only,
            foxglove=not ns.no_foxglove,
            zenoh_argv=tuple(zenoh_argv(ns, shared_only=True)),
            sets=tuple(ns.sets),
        )
    )


def _mcap_extra(cfg: ScenarioRunConfig) -> tuple[Any, ...]:
    """The Foxglove channels of log.mcap, when asked for and foxglove-sdk is installed."""
    if not (cfg.foxglove and cfg.write_outputs):
        return ()
    if importlib.util.find_spec("foxglove") is None:
        log.info("foxglove-sdk is not installed: log.mcap without the Foxglove channels")
        return ()
    from rabic_foxglove.recording import write_run_channels

    return (write_run_channels,)


def _run_one(name: str, cfg: ScenarioRunConfig, out: Path) -> dict[str, Any]:
    from rabic_scenarios.catalog import get_scenario
    from rabic_scenarios.runner import RunOptions, run_inprocess
    from rabic_scenarios.sweep.grid import Point, check_axes, make_axis, overrides_for, parse_assignment

    scenario = get_scenario(name)
    values = dict(parse_assignment(s) for s in cfg.sets)
    check_axes([name], [make_axis(k, [v]) for k, v in values.items()])
    scene, params, duration = overrides_for(Point(0, values), name)
    opts = RunOptions(
        no_obstacle=cfg.no_obstacle,
        params_file=cfg.params_file,
        duration_s=duration if duration is not None else cfg.duration_s,
        write_outputs=cfg.write_outputs,
        scene=scene,
        params=params,
        mcap_extra=_mcap_extra(cfg),
    )
    if cfg.transport == "zenoh":
        from rabic_scenarios.lockstep import run_over_zenoh

        return run_over_zenoh(scenario, out, opts, cfg.zenoh_argv)
    return run_inprocess(scenario, out, opts)


def _num(v: Any) -> str:
    return "    –  " if v is None else f"{v:7.1f}"


def _line(m: dict[str, Any]) -> str:
    return (
        f"{m['scenario']:4s} {m['controller']:5s} impact peak {_num(m.get('impact_peak_force_N'))} N  "
        f"mean [+0.1, +1.1] s {_num(m.get('post_impact_mean_force_N'))} N  "
        f"last 1 s {_num(m.get('last_1s_mean_force_N'))} N  "
        f"toppled {m['box_toppled']}  wall {m['wall_s']:.2f} s ({m['realtime_factor']}x)"
    )


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic scenario list|run`."""
    result: int = ns.scenario_run(ns)
    return result


def run_scenarios_of(cfg: ScenarioRunConfig) -> int:
    """Run and print a line per scenario."""
    from tqdm import tqdm

    from rabic_scenarios.catalog import SCENARIOS
    from rabic_scenarios.summary import write_summary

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
