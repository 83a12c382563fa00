"""What the sweep needs of a claim: a name, the scenarios whose metrics it compares, a
description, and ``evaluate(metrics_by_scenario) -> (holds, figures)``.

The paper's claims live in :mod:`rabic_scenarios.claims` (one module, shared with the
scenario acceptance tests); :func:`load_claims` adapts them to :class:`ClaimSpec`. Until that
module exists the sweep falls back to :data:`BUILTIN_CLAIMS`, a few of the paper's results
stated as in the scenario acceptance tests (``tests/scenarios/test_paper_scenarios.py``).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

Metrics = Mapping[str, Any]
Evaluation = tuple[bool, dict[str, float]]


class ClaimSpec(Protocol):
    """A claim as the sweep uses it."""

    @property
    def name(self) -> str:
        """Short identifier (a column of claims.csv)."""
        ...

    @property
    def scenarios(self) -> tuple[str, ...]:
        """The scenarios whose metrics it needs; evaluated at a point where all of them ran."""
        ...

    @property
    def description(self) -> str:
        """What it says, with the paper's sentence it encodes."""
        ...

    def evaluate(self, metrics_by_scenario: Mapping[str, Metrics]) -> Evaluation:
        """Whether it holds, and the figures it compared (``{label: value}``)."""
        ...


@dataclass(frozen=True, slots=True)
class Claim:
    """A :class:`ClaimSpec` made of a predicate.

    Attributes:
        name: identifier.
        scenarios: scenarios it needs.
        description: what it says and where the paper says it.
        predicate: ``metrics_by_scenario → (holds, figures)``.
    """

    name: str
    scenarios: tuple[str, ...]
    description: str
    predicate: Callable[[Mapping[str, Metrics]], Evaluation]

    def evaluate(self, metrics_by_scenario: Mapping[str, Metrics]) -> Evaluation:
        """See :class:`ClaimSpec`."""
        return self.predicate(metrics_by_scenario)


def _num(value: Any) -> float:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else math.nan


def _light_boxes_toppled(m: Mapping[str, Metrics]) -> Evaluation:
    t1, t2 = m["A.1"]["box_toppled"], m["A.2"]["box_toppled"]
    return t1 is True and t2 is True, {"A.1 toppled": float(t1 is True), "A.2 toppled": float(t2 is True)}


def _pd_keeps_pressing(m: Mapping[str, Metrics]) -> Evaluation:
    final, peak = _num(m["A.3"]["final_contact_force_N"]), _num(m["A.3"]["peak_contact_force_N"])
    return final >= 0.5 * peak, {"A.3 final F [N]": final, "A.3 peak F [N]": peak}


def _rabic_presses_less(m: Mapping[str, Metrics]) -> Evaluation:
    a, b = _num(m["A.3"]["post_impact_mean_force_N"]), _num(m["B.3"]["post_impact_mean_force_N"])
    return b < a, {"A.3 post-impact F [N]": a, "B.3 post-impact F [N]": b}


def _fr3_torque_relaxes(m: Mapping[str, Metrics]) -> Evaluation:
    c = _num(m["C"]["post_peak_mean_abs_tau_ext_Nm"][0])
    d = _num(m["D"]["post_peak_mean_abs_tau_ext_Nm"][0])
    return d < c, {"C joint-1 post-peak |τext| [Nm]": c, "D joint-1 post-peak |τext| [Nm]": d}


BUILTIN_CLAIMS: tuple[Claim, ...] = (
    Claim(
        "pd_knocks_light_boxes_over",
        ("A.1", "A.2"),
        "PD knocks the 2.5 kg and 5 kg boxes over (Scenario A: the light boxes fall).",
        _light_boxes_toppled,
    ),
    Claim(
        "pd_keeps_pressing_heavy_box",
        ("A.3",),
        "PD keeps pressing the 20 kg box: final force >= 50 % of its peak (Scenario A.3: the "
        "robot 'lacks sufficient actuation power to sustain the motion').",
        _pd_keeps_pressing,
    ),
    Claim(
        "rabic_presses_less_than_pd",
        ("A.3", "B.3"),
        "RABIC presses the 20 kg box less than PD in the second after the impact peak (Scenario B.3).",
        _rabic_presses_less,
    ),
    Claim(
        "fr3_rabic_torque_relaxes",
        ("C", "D"),
        "On the FR3, D's joint-1 |τext| in the second after its peak is lower than C's "
        "(Scenarios C/D: RABIC's collision torque relaxes, PD's does not).",
        _fr3_torque_relaxes,
    ),
)
"""The fallback claims (used while :mod:`rabic_scenarios.claims` does not exist)."""


@dataclass(frozen=True, slots=True)
class _Adapted:
    """A claim of :mod:`rabic_scenarios.claims`, seen as a :class:`ClaimSpec`: its predicate
    takes the metrics of its scenarios positionally, in the order of its roles."""

    name: str
    scenarios: tuple[str, ...]
    description: str
    predicate: Callable[..., Any]

    def evaluate(self, metrics_by_scenario: Mapping[str, Metrics]) -> Evaluation:
        return normalise(self.predicate(*(metrics_by_scenario[s] for s in self.scenarios)))


def _figure_items(figures: Any) -> dict[str, float]:
    if isinstance(figures, Mapping):
        return {str(k): _num(v) for k, v in figures.items()}
    out: dict[str, float] = {}
    for f in figures:  # Figure(name, value, op, bound, holds)
        label = f"{f.name} {getattr(f, 'op', '')} {getattr(f, 'bound', '')}".strip()
        value = f.value
        out[label] = float(value) if isinstance(value, bool) else _num(value)
    return out


def normalise(result: Any) -> Evaluation:
    """A claim's result as ``(holds, figures)``: a ``(bool, dict)`` pair, a bool, or an object
    with ``holds`` and ``figures`` (a dict, or comparisons with ``name``, ``value``, ``op``,
    ``bound``: :class:`rabic_scenarios.claims.ClaimResult`)."""
    if isinstance(result, bool):
        return result, {}
    if isinstance(result, tuple) and len(result) == 2 and isinstance(result[0], bool):
        return result[0], _figure_items(result[1])
    if hasattr(result, "holds"):
        return bool(result.holds), _figure_items(getattr(result, "figures", {}))
    raise TypeError(f"a claim returned {type(result).__name__}: expected (bool, dict), bool or a ClaimResult")


def adapt_module(module: Any) -> list[ClaimSpec]:
    """The claims of a module whose ``CLAIMS`` lists specs with ``predicate`` and ``roles``
    (the scenarios it reads, in argument order; :mod:`rabic_scenarios.claims`).

    A predicate used for several roles (``pd_knocks_light_box_over`` on A.1 and on A.2) gets
    the roles in its name; claims on free-space runs (``B.1-free``) are left out: a sweep
    runs the scenarios with their obstacle.
    """
    specs = [s for s in module.CLAIMS if not any(r.endswith("-free") for r in s.roles)]
    counts: dict[str, int] = {}
    for s in specs:
        counts[s.predicate.__name__] = counts.get(s.predicate.__name__, 0) + 1
    out: list[ClaimSpec] = []
    for s in specs:
        name = s.predicate.__name__
        if counts[name] > 1:
            name = f"{name}[{','.join(s.roles)}]"
        doc = " ".join((s.predicate.__doc__ or "").split("\n\n")[0].split())
        out.append(_Adapted(name, tuple(s.roles), doc, s.predicate))
    return out


def load_claims() -> list[ClaimSpec]:
    """The paper's claims: :mod:`rabic_scenarios.claims` if it exists, else :data:`BUILTIN_CLAIMS`."""
    try:
        module = importlib.import_module("rabic_scenarios.claims")
    except ModuleNotFoundError as exc:
        if exc.name != "rabic_scenarios.claims":
            raise
        return list(BUILTIN_CLAIMS)
    return adapt_module(module)


def evaluate_point(
    claims: Iterable[ClaimSpec], metrics_by_scenario: Mapping[str, Metrics]
) -> dict[str, Evaluation | None]:
    """Every claim at one point; None where a scenario it needs did not run (or failed)."""
    out: dict[str, Evaluation | None] = {}
    for claim in claims:
        if all(s in metrics_by_scenario for s in claim.scenarios):
            out[claim.name] = claim.evaluate(metrics_by_scenario)
        else:
            out[claim.name] = None
    return out
