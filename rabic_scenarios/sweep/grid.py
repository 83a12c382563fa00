"""A sweep's grid: the scenarios (PAIRS), the axes (``--set KEY=JSONLIST``, ``--grid FILE``),
their Cartesian product, and the runs it takes, each keyed by the hash of its configuration.

Keys: ``scene.<field>`` (a field of the scenario's scene parameters, the names of
``metrics.json``'s ``scene_params``; the pushed box also as ``scene.box_mass_kg`` /
``box_solref`` / ``box_friction`` on either robot), ``params.<field>`` (a field of the
controller parameter set, nested ones dotted: ``params.impedance.Br``; it applies to the
scenarios whose parameter set has it, so ``params.k1`` varies RABIC and leaves its PD
baseline alone), ``duration`` [s]. A key ending in ``*`` scales the paper's value:
``params.k1*=[0.5,1,2]``.

Everything is checked here, before a run starts: an unknown key, a value of the wrong type
or shape, an empty list or a value out of a parameter's range raise one
:class:`ParameterError` naming the key and what exists.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller_service.params import load_shipped
from rabic_contract.errors import ParameterError
from rabic_scenarios.catalog import SCENARIOS, get_scenario
from rabic_scenarios.overrides import has_param, param_keys, scene_field, split_key

PAPER_PAIRS: tuple[tuple[str, str], ...] = (("A.1", "B.1"), ("A.2", "B.2"), ("A.3", "B.3"), ("C", "D"))
"""The paper's PD/RABIC comparisons; ``all`` runs every one."""

DURATION_KEY = "duration"
PREFIXES = ("scene.", "params.")


@dataclass(frozen=True, slots=True)
class Axis:
    """One axis of the grid.

    Attributes:
        key: ``scene.<field>``, ``params.<field>`` or ``duration``; a trailing ``*`` scales.
        values: the values, in order (JSON values: numbers, lists, bools, strings).
    """

    key: str
    values: tuple[Any, ...]

    @property
    def column(self) -> str:
        """Its column name in results.csv / claims.csv (the key itself)."""
        return self.key


def parse_assignment(text: str) -> tuple[str, Any]:
    """``KEY=JSON`` → ``(KEY, value)``; ``params.k1*=2`` → ``("params.k1*", 2)``.

    Raises:
        ParameterError: no ``=``, or the value is not JSON.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ParameterError(
            "--set", f"{text!r} has no KEY=VALUE", "KEY=JSON, e.g. scene.red_box_mass_kg=[5,20]"
        )
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        raise ParameterError(
            key, f"{raw!r} is not JSON", "a JSON value, e.g. [5, 20] or [[0.1, 1]]"
        ) from None
    return key, value


def parse_set(text: str) -> Axis:
    """One ``--set KEY=JSONLIST`` (the list's items are the axis values)."""
    key, value = parse_assignment(text)
    return make_axis(key, value)


def make_axis(key: str, values: Any) -> Axis:
    """An axis from a key and a list of values.

    Raises:
        ParameterError: not a list, or an empty one.
    """
    if not isinstance(values, list):
        raise ParameterError(
            key, f"is {values!r}", "a JSON list of values, e.g. [5, 20] (arrays: [[...], [...]])"
        )
    if not values:
        raise ParameterError(key, "is an empty list", "at least one value")
    return Axis(key, tuple(values))


def load_grid(path: str | Path) -> tuple[str | None, list[Axis]]:
    """A grid file: ``pairs = "A.3:B.3"`` (optional) and a ``[set]`` table of ``KEY = [values]``.

    Raises:
        ParameterError: not TOML, unknown top-level keys, or a bad axis.
    """
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(str(path), f"cannot be read as TOML ({exc})", "a TOML grid file") from None
    for key in data:
        if key not in ("pairs", "set"):
            raise ParameterError(f"{path}: {key}", "is unknown", "pairs, [set]")
    pairs = data.get("pairs")
    if pairs is not None and not isinstance(pairs, str):
        raise ParameterError(f"{path}: pairs", f"is {pairs!r}", 'a string such as "A.3:B.3" or "all"')
    table = data.get("set", {})
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: set", "is not a table", "[set] with KEY = [values]")
    return pairs, [make_axis(k, v) for k, v in table.items()]


def parse_pairs(text: str) -> tuple[str, ...]:
    """``"A.3:B.3"``, ``"C:D,A.1:B.1"``, ``"B.3"`` or ``"all"`` → the scenario names, in order.

    Raises:
        ParameterError: an unknown scenario name.
    """
    groups = [g for g in text.replace(" ", "").split(",") if g]
    if not groups:
        raise ParameterError("PAIRS", f"{text!r} names no scenario", "e.g. A.3:B.3, C:D or all")
    names: list[str] = []
    for group in groups:
        members = [n for p in PAPER_PAIRS for n in p] if group == "all" else group.split(":")
        for name in members:
            get_scenario(name)
            if name not in names:
                names.append(name)
    return tuple(names)


@dataclass(frozen=True, slots=True)
class Point:
    """One point of the grid: a value per axis.

    Attributes:
        index: its position in the product (0-based, the first axis varies slowest).
        values: ``{axis key: value}``.
    """

    index: int
    values: dict[str, Any]

    def label(self) -> str:
        """``key=value, ...`` (for the report)."""
        return ", ".join(f"{k}={json.dumps(v)}" for k, v in self.values.items()) or "(the paper's values)"


def points_of(axes: Sequence[Axis]) -> list[Point]:
    """The Cartesian product of the axes (one point for no axes)."""
    keys = [a.key for a in axes]
    return [
        Point(i, dict(zip(keys, combo, strict=True)))
        for i, combo in enumerate(itertools.product(*(a.values for a in axes)))
    ]


def check_axes(scenarios: Sequence[str], axes: Sequence[Axis]) -> None:
    """Keys exist for these scenarios, no key twice; values are checked by :func:`plan_runs`.

    Raises:
        ParameterError: the first bad key, with what exists.
    """
    seen: set[str] = set()
    for axis in axes:
        bare, _ = split_key(axis.key)
        if bare in seen:
            raise ParameterError(axis.key, "is given twice", "each key once (one axis per key)")
        seen.add(bare)
        if bare == DURATION_KEY:
            if split_key(axis.key)[1]:
                raise ParameterError(axis.key, "scales the duration", "duration=[seconds, ...]")
            for v in axis.values:
                if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
                    raise ParameterError(axis.key, f"has {v!r}", "durations [s] > 0")
            continue
        if bare.startswith("scene."):
            for model in sorted({SCENARIOS[s].model for s in scenarios}):
                scene_field(model, bare.removeprefix("scene."))
            continue
        if bare.startswith("params."):
            field = bare.removeprefix("params.")
            sets = [load_shipped(SCENARIOS[s].params) for s in scenarios]
            if not any(has_param(p, field) for p in sets):
                known = sorted({k for p in sets for k in param_keys(p)})
                raise ParameterError(axis.key, f"is no parameter of {', '.join(scenarios)}", ", ".join(known))
            continue
        raise ParameterError(axis.key, "is unknown", "scene.<field>, params.<field>, duration")


def overrides_for(point: Point, scenario: str) -> tuple[dict[str, Any], dict[str, Any], float | None]:
    """(scene overrides, params overrides, duration) of one scenario at one point."""
    scene: dict[str, Any] = {}
    params: dict[str, Any] = {}
    duration: float | None = None
    shipped = load_shipped(SCENARIOS[scenario].params)
    for key, value in point.values.items():
        if key == DURATION_KEY:
            duration = float(value)
        elif key.startswith("scene."):
            scene[key.removeprefix("scene.")] = value
        elif has_param(shipped, key.removeprefix("params.")):
            params[key.removeprefix("params.")] = value
    return scene, params, duration
