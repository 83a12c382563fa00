"""The runs of a sweep: one per scenario and grid point, keyed by the hash of its full
configuration (two points that give a scenario the same configuration share its run: a
``params.k1`` axis leaves the PD baseline of a pair alone, so PD runs once)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rabic_scenarios.catalog import get_scenario
from rabic_scenarios.runner import RunOptions, run_config_hash
from rabic_scenarios.sweep.grid import Axis, Point, check_axes, overrides_for, points_of


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run of a sweep.

    Attributes:
        run_id: ``<scenario>-<config hash>``, its directory under ``runs/``.
        scenario: scenario name.
        opts: how it runs (the point's overrides).
        config_hash: :func:`~rabic_scenarios.overrides.config_hash` of its configuration.
    """

    run_id: str
    scenario: str
    opts: RunOptions
    config_hash: str


@dataclass(frozen=True, slots=True)
class Plan:
    """What a sweep runs.

    Attributes:
        scenarios: scenario names, in order.
        axes: the grid's axes.
        points: their Cartesian product.
        runs: the distinct runs, by id, in first-use order.
        cells: ``(point index, scenario) → run id``.
    """

    scenarios: tuple[str, ...]
    axes: tuple[Axis, ...]
    points: tuple[Point, ...]
    runs: dict[str, RunSpec]
    cells: dict[tuple[int, str], str]


def plan_runs(scenarios: Sequence[str], axes: Sequence[Axis], write_outputs: bool) -> Plan:
    """Check the grid and hash every run, before any starts.

    Raises:
        ParameterError: a bad key, or a value of the wrong type, shape or range (the
            scene's and the parameter set's own validation, run for every point here).
    """
    check_axes(scenarios, axes)
    points = points_of(axes)
    runs: dict[str, RunSpec] = {}
    cells: dict[tuple[int, str], str] = {}
    for point in points:
        for name in scenarios:
            scene, params, duration = overrides_for(point, name)
            opts = RunOptions(duration_s=duration, write_outputs=write_outputs, scene=scene, params=params)
            digest = run_config_hash(get_scenario(name), opts)  # builds (validates) scene and params
            run_id = f"{name}-{digest}"
            runs.setdefault(run_id, RunSpec(run_id, name, opts, digest))
            cells[(point.index, name)] = run_id
    return Plan(tuple(scenarios), tuple(axes), tuple(points), runs, cells)
