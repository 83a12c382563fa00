"""Plots of a 1- or 2-axis sweep: a key metric over the grid per scenario (a line over one
axis, a heat map over two), the points where a claim fails marked with a red ×.

Axis values are placed by their position in the axis (their labels are the JSON values), so
list values such as a ``solref`` pair plot as well as numbers.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rabic_scenarios.sweep.claims_api import Evaluation
from rabic_scenarios.sweep.outputs import KEY_METRICS, Outcome, point_metrics
from rabic_scenarios.sweep.plan import Plan

PLOTTED = (
    "peak_contact_force_N",
    "post_impact_mean_force_N",
    "final_contact_force_N",
    "box_displacement_m",
    "peak_abs_tau_ext_j1_Nm",
    "post_peak_mean_abs_tau_ext_j1_Nm",
)


def _value(m: Mapping[str, Any] | None, metric: str) -> float:
    if m is None:
        return math.nan
    get = dict(KEY_METRICS)[metric]
    v = get(m)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def write_sweep_plots(
    plan: Plan,
    outcomes: Mapping[str, Outcome],
    evaluations: Sequence[Mapping[str, Evaluation | None]],
    out_dir: Path,
) -> list[str]:
    """PNGs ``sweep_<metric>.png`` in ``out_dir`` for grids of 1 or 2 axes with more than one
    value (single-valued axes, e.g. a fixed ``duration``, do not count); their file names."""
    varying = [a for a in plan.axes if len(a.values) > 1]
    if len(varying) not in (1, 2):
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    failing = {i for i, ev in enumerate(evaluations) if any(e is not None and not e[0] for e in ev.values())}
    shape = tuple(len(a.values) for a in varying)  # the product's order, singleton axes dropped
    labels = [[json.dumps(v) for v in a.values] for a in varying]
    written: list[str] = []
    for metric in PLOTTED:
        grids = {}
        for name in plan.scenarios:
            vals = np.array(
                [_value(point_metrics(plan, outcomes, p.index).get(name), metric) for p in plan.points]
            ).reshape(shape)
            if np.isfinite(vals).any():
                grids[name] = vals
        if not grids:
            continue
        fail_mask = np.array([p.index in failing for p in plan.points]).reshape(shape)
        if len(shape) == 1:
            fig, ax = plt.subplots(figsize=(6.4, 4.0))
            x = np.arange(shape[0])
            for name, vals in grids.items():
                ax.plot(x, vals, marker="o", label=name)
                ax.plot(x[fail_mask], vals[fail_mask], "x", color="red", markersize=12, mew=2)
            ax.set_xticks(x, labels[0], rotation=30)
            ax.set_xlabel(varying[0].key)
            ax.set_ylabel(metric)
            ax.legend(title="× a claim fails", fontsize=8)
            ax.grid(alpha=0.3)
        else:
            ncols = min(4, len(grids))
            nrows = -(-len(grids) // ncols)
            fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.8 * nrows), squeeze=False)
            for ax in axes.flat[len(grids) :]:
                ax.set_visible(False)
            for ax, (name, vals) in zip(axes.flat, grids.items(), strict=False):
                im = ax.imshow(vals.T, origin="lower", aspect="auto", cmap="viridis")
                fig.colorbar(im, ax=ax, shrink=0.85)
                ii, jj = np.nonzero(fail_mask)
                ax.plot(ii, jj, "x", color="red", markersize=12, mew=2)
                ax.set_xticks(range(shape[0]), labels[0], rotation=30, fontsize=7)
                ax.set_yticks(range(shape[1]), labels[1], fontsize=7)
                ax.set_xlabel(varying[0].key, fontsize=8)
                ax.set_ylabel(varying[1].key, fontsize=8)
                ax.set_title(name, fontsize=9)
        fig.suptitle(f"{metric} (red ×: a claim fails)", fontsize=10)
        fig.tight_layout()
        fname = f"sweep_{metric}.png"
        fig.savefig(out_dir / fname, dpi=90)
        plt.close(fig)
        written.append(fname)
    return written
