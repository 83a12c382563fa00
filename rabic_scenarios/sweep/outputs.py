"""A sweep's tables and report: results.csv (a row per point and scenario), claims.csv (a row
per point), report.md (per claim: where it holds and where it fails; the axes; the command).

Rows are in grid order (point, then scenario), whatever order the runs finished in, so two
engines give the same files apart from the ``wall_s`` column.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rabic_scenarios.sweep.claims_api import ClaimSpec, Evaluation, evaluate_point
from rabic_scenarios.sweep.plan import Plan


def _first(key: str) -> Callable[[Mapping[str, Any]], Any]:
    def get(m: Mapping[str, Any]) -> Any:
        v = m.get(key)
        return v[0] if isinstance(v, list) and v else None

    return get


KEY_METRICS: tuple[tuple[str, Callable[[Mapping[str, Any]], Any]], ...] = (
    ("impact_time_s", lambda m: m.get("impact_time_s")),
    ("peak_contact_force_N", lambda m: m.get("peak_contact_force_N")),
    ("post_impact_mean_force_N", lambda m: m.get("post_impact_mean_force_N")),
    ("final_contact_force_N", lambda m: m.get("final_contact_force_N")),
    ("box_toppled", lambda m: m.get("box_toppled")),
    ("box_displacement_m", lambda m: m.get("box_displacement_m")),
    ("peak_abs_tau_ext_j1_Nm", _first("peak_abs_tau_ext_Nm")),
    ("post_peak_mean_abs_tau_ext_j1_Nm", _first("post_peak_mean_abs_tau_ext_Nm")),
    ("all_finite", lambda m: m.get("all_finite")),
)
"""(column, getter) of the metrics results.csv carries (joint 1 of per-joint vectors)."""


@dataclass(frozen=True, slots=True)
class Outcome:
    """What is known of one run when the tables are written.

    Attributes:
        metrics: its metrics.json (None: failed or not run).
        status: ``ok``, ``skipped`` (done by an earlier sweep), ``failed`` or ``not run``.
        wall_s: task wall time [s] (0 when skipped or not run).
        error: why it failed.
    """

    metrics: dict[str, Any] | None
    status: str
    wall_s: float = 0.0
    error: str = ""


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | dict):
        return json.dumps(value)
    return str(value)


def write_results_csv(plan: Plan, outcomes: Mapping[str, Outcome], path: Path) -> None:
    """results.csv: a row per (point, scenario)."""
    axis_cols = [a.column for a in plan.axes]
    header = ["point", "scenario", "controller", "run_id", "config_hash", *axis_cols, "status"]
    header += [name for name, _ in KEY_METRICS] + ["wall_s"]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for point in plan.points:
            for name in plan.scenarios:
                run = plan.runs[plan.cells[(point.index, name)]]
                out = outcomes.get(run.run_id, Outcome(None, "not run"))
                m = out.metrics or {}
                row = [point.index, name, m.get("controller", ""), run.run_id, run.config_hash]
                row += [_cell(point.values[c]) for c in axis_cols] + [out.status]
                row += [_cell(get(m)) if m else "" for _, get in KEY_METRICS]
                row.append(f"{out.wall_s:.3f}")
                w.writerow(row)


def point_metrics(plan: Plan, outcomes: Mapping[str, Outcome], index: int) -> dict[str, dict[str, Any]]:
    """``{scenario: metrics}`` of the runs of one point that finished."""
    out: dict[str, dict[str, Any]] = {}
    for name in plan.scenarios:
        o = outcomes.get(plan.cells[(index, name)])
        if o is not None and o.metrics is not None:
            out[name] = o.metrics
    return out


def evaluate_claims(
    plan: Plan, outcomes: Mapping[str, Outcome], claims: Sequence[ClaimSpec]
) -> list[dict[str, Evaluation | None]]:
    """Every claim at every point (index = point index)."""
    return [evaluate_point(claims, point_metrics(plan, outcomes, p.index)) for p in plan.points]


def write_claims_csv(
    plan: Plan,
    claims: Sequence[ClaimSpec],
    evaluations: Sequence[Mapping[str, Evaluation | None]],
    path: Path,
) -> None:
    """claims.csv: a row per point, each claim ``true``/``false`` (empty: not evaluated)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["point", *[a.column for a in plan.axes], *[c.name for c in claims]])
        for point, ev in zip(plan.points, evaluations, strict=True):
            cells = ["" if ev[c.name] is None else _cell(ev[c.name][0]) for c in claims]  # type: ignore[index]
            w.writerow([point.index, *[_cell(point.values[a.column]) for a in plan.axes], *cells])


def _figures(fig: Mapping[str, float]) -> str:
    return "; ".join(f"{k} = {v:.4g}" if math.isfinite(v) else f"{k} = n/a" for k, v in fig.items())


def write_report(
    plan: Plan,
    claims: Sequence[ClaimSpec],
    evaluations: Sequence[Mapping[str, Evaluation | None]],
    outcomes: Mapping[str, Outcome],
    command: str,
    path: Path,
    plots: Sequence[str] = (),
) -> None:
    """report.md."""
    n_runs = len(plan.runs)
    status = [outcomes.get(r, Outcome(None, "not run")).status for r in plan.runs]
    lines = [
        "# Sweep report",
        "",
        f"Command: `{command}`",
        "",
        f"Scenarios: {', '.join(plan.scenarios)}. {len(plan.points)} point(s), {n_runs} distinct run(s): "
        f"{status.count('ok')} ran, {status.count('skipped')} reused (--resume), "
        f"{status.count('failed')} failed, {status.count('not run')} not run.",
        "",
        "## Axes",
        "",
    ]
    if plan.axes:
        lines += [f"- `{a.key}`: {', '.join(json.dumps(v) for v in a.values)}" for a in plan.axes]
    else:
        lines.append("- none (the paper's values)")
    lines += ["", "## Claims", ""]
    lines += ["| claim | holds at | of points evaluated |", "|---|---|---|"]
    for c in claims:
        evs = [ev[c.name] for ev in evaluations if ev[c.name] is not None]
        held = sum(1 for e in evs if e is not None and e[0])
        frac = f"{held / len(evs):.0%} ({held})" if evs else "not evaluated"
        lines.append(f"| `{c.name}` | {frac} | {len(evs)} |")
    for c in claims:
        lines += ["", f"### `{c.name}`", "", c.description, "", f"Needs: {', '.join(c.scenarios)}."]
        fails = [(p, ev[c.name]) for p, ev in zip(plan.points, evaluations, strict=True)]
        failing = [(p, e) for p, e in fails if e is not None and not e[0]]
        if not any(e is not None for _, e in fails):
            lines += ["", "Not evaluated: the sweep did not run (or lost) a scenario it needs."]
        elif not failing:
            lines += ["", "Holds at every point evaluated."]
        else:
            lines += ["", "Fails at:", ""]
            lines += [f"- point {p.index} ({p.label()}): {_figures(e[1])}" for p, e in failing]
    failed = [(r, outcomes[r]) for r in plan.runs if r in outcomes and outcomes[r].status == "failed"]
    if failed:
        lines += ["", "## Failed runs", ""]
        lines += [f"- `{r}`: {o.error.splitlines()[0] if o.error else '?'}" for r, o in failed]
    if plots:
        lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in plots]
    lines += [
        "",
        "Files: `results.csv` (a row per point and scenario), `claims.csv` (a row per point), "
        "`runs/<scenario>-<config hash>/metrics.json`.",
        "",
    ]
    path.write_text("\n".join(lines))
