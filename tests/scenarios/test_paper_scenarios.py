"""The paper's scenarios A-D, in-process and deterministic: the acceptance of the core.

Every scenario runs once (1 ms steps, same initial state), and the paper's qualitative
results are judged by the predicates of :mod:`rabic_scenarios.claims` (each one names the
sentence of Section 4 it encodes and the thresholds of issue 11), so these tests, a single
``rabic scenario run`` and a parameter sweep apply the same rules to the same metrics.

Claims that the emulated scenes cannot meet for a physical reason are xfails with that
reason (a measured bound, see the README's "Where the emulator differs from the paper"); such
a test fails if its claim starts to hold, so the list cannot go stale.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from rabic_contract.robot import RobotMeta
from rabic_scenarios.catalog import SCENARIOS, get_scenario
from rabic_scenarios.claims import CLAIMS, ClaimSpec
from rabic_scenarios.runner import RunOptions, run_inprocess

pytestmark = pytest.mark.scenarios

_cache: dict[str, dict[str, Any]] = {}


def metrics(key: str) -> dict[str, Any]:
    """Metrics of the run ``key``: a scenario name, ``-free`` for its free-space run."""
    if key not in _cache:
        name, _, free = key.partition("-")
        _cache[key] = run_inprocess(
            get_scenario(name), None, RunOptions(no_obstacle=bool(free), write_outputs=False)
        )
    return _cache[key]


# claim name, roles -> why it cannot hold in the emulated scene (measured); none today
PHYSICAL_BOUNDS: dict[tuple[str, tuple[str, ...]], str] = {}


def _id(spec: ClaimSpec) -> str:
    return f"{spec.name}[{','.join(spec.roles)}]"


@pytest.mark.parametrize("spec", CLAIMS, ids=_id)
def test_paper_claim(spec: ClaimSpec) -> None:
    bound = PHYSICAL_BOUNDS.get((spec.name, spec.roles))
    result = spec.predicate(*(metrics(r) for r in spec.roles))
    if bound is not None:
        assert not result.holds, f"{result.text()} now holds: remove it from PHYSICAL_BOUNDS"
        pytest.xfail(f"{bound}: {result.text()}")
    assert result.holds, result.text()


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_signal_finite_and_torques_within_limits(name: str) -> None:
    m = metrics(name)
    assert m["all_finite"] is True
    from rabic_scenarios.factories import make_backend

    sc = get_scenario(name)
    backend = make_backend(sc.model, sc.name, sc.box_mass_kg)
    meta: RobotMeta = backend.meta
    backend.close()
    assert np.all(np.asarray(m["peak_abs_tau_Nm"]) <= np.asarray(meta.tau_max_Nm) + 1e-9)


def test_runs_are_deterministic() -> None:
    a = run_inprocess(get_scenario("C"), None, RunOptions(duration_s=1.0, write_outputs=False))
    b = run_inprocess(get_scenario("C"), None, RunOptions(duration_s=1.0, write_outputs=False))
    for m in (a, b):
        m.pop("wall_s")
        m.pop("realtime_factor")
    assert a == b
