"""A sweep from its configuration to DIR: plan (every check before anything is written),
resume, run on an engine with a progress bar, write the tables, report and plots."""

from __future__ import annotations

import json
import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rabic_contract.errors import ParameterError
from rabic_scenarios.sweep.claims_api import load_claims
from rabic_scenarios.sweep.grid import Axis, load_grid, parse_pairs, parse_set
from rabic_scenarios.sweep.outputs import (
    Outcome,
    evaluate_claims,
    write_claims_csv,
    write_report,
    write_results_csv,
)
from rabic_scenarios.sweep.plan import Plan, plan_runs
from rabic_scenarios.sweep.plots import write_sweep_plots
from rabic_scenarios.sweep.task import RunResult, RunTask

ENGINES = ("local", "ray")


@dataclass(frozen=True, slots=True)
class SweepConfig:
    """What `rabic sweep` was asked to do.

    Attributes:
        pairs: PAIRS (``A.3:B.3``, ``C:D``, ``all``, comma-separated groups); None: the grid file's.
        sets: the ``--set KEY=JSONLIST`` arguments, in order.
        grid_file: a TOML grid (``pairs``, ``[set]``), its axes before the ``--set`` ones.
        out_dir: output directory.
        engine: ``local`` or ``ray``.
        address: Ray address (``auto``, ``HOST:PORT``, ``ray://HOST:PORT``); None: a local instance.
        workers: processes of the local pool / CPUs of a local Ray instance.
        resume: skip runs whose metrics.json carries the same configuration hash.
        metrics_only: no plots or MCAP log per run.
    """

    pairs: str | None
    sets: tuple[str, ...]
    out_dir: str
    grid_file: str | None = None
    engine: str = "local"
    address: str | None = None
    workers: int | None = None
    resume: bool = False
    metrics_only: bool = False

    def command(self, *, resume: bool | None = None) -> str:
        """The `rabic sweep` command line that makes this sweep."""
        argv = ["rabic", "sweep"] + ([self.pairs] if self.pairs else [])
        if self.grid_file:
            argv += ["--grid", self.grid_file]
        for s in self.sets:
            argv += ["--set", s]
        argv += ["--out", self.out_dir]
        if self.engine != "local":
            argv += ["--engine", self.engine]
        if self.address:
            argv += ["--address", self.address]
        if self.workers is not None:
            argv += ["--workers", str(self.workers)]
        if self.metrics_only:
            argv.append("--metrics-only")
        if self.resume if resume is None else resume:
            argv.append("--resume")
        return shlex.join(argv)


def build_plan(cfg: SweepConfig) -> Plan:
    """The sweep's plan (everything checked; nothing written).

    Raises:
        ParameterError: bad PAIRS, axes, values or engine.
    """
    if cfg.engine not in ENGINES:
        raise ParameterError("--engine", f"is {cfg.engine!r}", ", ".join(ENGINES))
    if cfg.workers is not None and cfg.workers < 1:
        raise ParameterError("--workers", f"is {cfg.workers}", ">= 1")
    axes: list[Axis] = []
    pairs = cfg.pairs
    if cfg.grid_file:
        grid_pairs, axes = load_grid(cfg.grid_file)
        pairs = pairs or grid_pairs
    axes += [parse_set(s) for s in cfg.sets]
    if not pairs:
        raise ParameterError("PAIRS", "is missing", "e.g. A.3:B.3, C:D or all (or pairs = ... in --grid)")
    return plan_runs(parse_pairs(pairs), axes, write_outputs=not cfg.metrics_only)


def _done_before(run_dir: Path, config_hash: str) -> dict[str, Any] | None:
    """The metrics of an earlier run with this configuration, if there is one."""
    try:
        metrics: dict[str, Any] = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    return metrics if metrics.get("config_hash") == config_hash else None


def run_sweep(cfg: SweepConfig) -> int:
    """Run a sweep; 0 when every run finished, 1 when some failed, 130 when interrupted."""
    from tqdm import tqdm

    plan = build_plan(cfg)
    if cfg.engine == "ray":
        from rabic_scenarios.sweep.ray_engine import import_ray

        import_ray(local=not cfg.address)  # a missing extra is an error before anything is written
    out = Path(cfg.out_dir)
    runs_dir = out / "runs"
    outcomes: dict[str, Outcome] = {}
    if cfg.resume:
        for run in plan.runs.values():
            m = _done_before(runs_dir / run.run_id, run.config_hash)
            if m is not None:
                outcomes[run.run_id] = Outcome(m, "skipped")
    todo = [r for r in plan.runs.values() if r.run_id not in outcomes]
    workers = cfg.workers or os.cpu_count() or 1
    print(
        f"sweep: {len(plan.points)} point(s) x {len(plan.scenarios)} scenario(s), {len(plan.runs)} run(s): "
        f"{len(outcomes)} already done, {len(todo)} to run on {cfg.engine}",
        flush=True,
    )
    runs_dir.mkdir(parents=True, exist_ok=True)
    local = cfg.engine == "local"
    tasks = [RunTask(r.run_id, r.scenario, r.opts, str(runs_dir / r.run_id) if local else None) for r in todo]
    bar = tqdm(total=len(plan.runs), initial=len(outcomes), unit="run", desc="sweep", file=sys.stderr)
    failed = 0

    def on_result(res: RunResult) -> None:
        nonlocal failed
        if res.ok and res.files:
            run_dir = runs_dir / res.run_id
            run_dir.mkdir(parents=True, exist_ok=True)
            for name in sorted(res.files, key=lambda n: n == "metrics.json"):  # metrics.json last
                (run_dir / name).write_bytes(res.files[name])
        if not res.ok:
            failed += 1
            tqdm.write(f"run {res.run_id} failed: {res.error.splitlines()[0] if res.error else '?'}")
        outcomes[res.run_id] = Outcome(res.metrics, "ok" if res.ok else "failed", res.wall_s, res.error)
        bar.update(1)
        bar.set_postfix(done=sum(o.status != "failed" for o in outcomes.values()), failed=failed)

    interrupted = False
    try:
        if not tasks:
            pass  # everything was done before (--resume): no pool, no cluster
        elif local:
            from rabic_scenarios.sweep.local_engine import run_local

            run_local(tasks, workers, on_result)
        else:
            from rabic_scenarios.sweep.ray_engine import run_ray

            run_ray(tasks, cfg.address, workers, on_result)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    write_outputs(plan, outcomes, cfg, out)
    if interrupted:
        left = len(plan.runs) - len(outcomes)
        print(
            f"interrupted: {len(outcomes)} of {len(plan.runs)} runs done, {left} left. Resume with:\n"
            f"  {cfg.command(resume=True)}",
            file=sys.stderr,
        )
        return 130
    print(f"wrote {out / 'results.csv'}, {out / 'claims.csv'}, {out / 'report.md'}")
    return 1 if failed else 0


def write_outputs(plan: Plan, outcomes: dict[str, Outcome], cfg: SweepConfig, out: Path) -> None:
    """results.csv, claims.csv, report.md and (1-2 axes) the plots."""
    claims = load_claims()
    evaluations = evaluate_claims(plan, outcomes, claims)
    write_results_csv(plan, outcomes, out / "results.csv")
    write_claims_csv(plan, claims, evaluations, out / "claims.csv")
    plots = write_sweep_plots(plan, outcomes, evaluations, out)
    write_report(plan, claims, evaluations, outcomes, cfg.command(), out / "report.md", plots)
    for c in claims:
        evs = [ev[c.name] for ev in evaluations if ev[c.name] is not None]
        if evs:
            held = sum(1 for e in evs if e is not None and e[0])
            print(f"  {c.name}: holds at {held} of {len(evs)} point(s)")
