"""One run of a sweep as a task for either engine (a picklable top-level function)."""

from __future__ import annotations

import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rabic_scenarios.runner import RunOptions


@dataclass(frozen=True, slots=True)
class RunTask:
    """What a worker runs.

    Attributes:
        run_id: the run's id (its directory name).
        scenario: scenario name.
        opts: run options with the point's overrides.
        run_dir: where to write the run's files; None: a temporary directory, and the files
            come back in the result (a Ray worker on another machine cannot write the
            driver's output directory).
    """

    run_id: str
    scenario: str
    opts: RunOptions
    run_dir: str | None


@dataclass(frozen=True, slots=True)
class RunResult:
    """What comes back from a worker.

    Attributes:
        run_id: the run's id.
        ok: whether the run finished.
        metrics: its metrics.json as a dict (None when it failed).
        error: why it failed ("" when ok).
        wall_s: wall time of the whole task, model build and outputs included [s].
        files: ``{file name: content}`` of the run's files when the task had no ``run_dir``.
    """

    run_id: str
    ok: bool
    metrics: dict[str, Any] | None
    error: str = ""
    wall_s: float = 0.0
    files: dict[str, bytes] = field(default_factory=dict)


def execute(task: RunTask) -> RunResult:
    """Run one task in this process; a failing run is a result, not an exception."""
    from rabic_scenarios.catalog import get_scenario
    from rabic_scenarios.runner import run_inprocess

    t0 = time.perf_counter()
    try:
        scenario = get_scenario(task.scenario)
        if task.run_dir is not None:
            metrics = run_inprocess(scenario, None, task.opts, run_dir=Path(task.run_dir))
            return RunResult(task.run_id, True, metrics, wall_s=time.perf_counter() - t0)
        with tempfile.TemporaryDirectory(prefix="rabic-sweep-") as tmp:
            metrics = run_inprocess(scenario, None, task.opts, run_dir=Path(tmp))
            files = {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir()) if p.is_file()}
        return RunResult(task.run_id, True, metrics, wall_s=time.perf_counter() - t0, files=files)
    except Exception as exc:  # a diverging or invalid run: recorded, the sweep goes on
        error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=5)}"
        return RunResult(task.run_id, False, None, error=error, wall_s=time.perf_counter() - t0)
