"""Scene and controller-parameter overrides of a run, and the hash of a run's configuration.

An override is a key and a value: ``"red_box_mass_kg": 5.0`` sets a field of the scene
parameters (:class:`~robot_emulator.scenes.WMMSceneParams` / ``FR3SceneParams``),
``"impedance.Br": [...]`` a (nested) field of the controller parameters. A key ending in
``*`` scales the scenario's value instead (``"k1*": 2.0``: twice the paper's k1). The new
value goes through the dataclass's own validation (``dataclasses.replace``), so a range
error is the parameter class's :class:`ParameterError`.

The pushed box has one name on both robots: on the WMM ``box_mass_kg``, ``box_solref`` and
``box_friction`` stand for ``red_box_mass_kg``, ``red_box_solref`` and ``red_box_friction``
(:data:`SCENE_ALIASES`), so ``rabic sweep all`` can vary it on every scenario.

Only numpy-free standard library and the parameter classes are imported (no MuJoCo).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from importlib.metadata import version
from typing import Any

from controller_service.params import ControllerParams
from rabic_contract.errors import ParameterError
from robot_emulator.scenes import FR3SceneParams, WMMSceneParams

SceneParams = FR3SceneParams | WMMSceneParams

SCENE_ALIASES: dict[str, dict[str, str]] = {
    "wmm": {
        "box_mass_kg": "red_box_mass_kg",
        "box_solref": "red_box_solref",
        "box_friction": "red_box_friction",
    },
    "fr3": {},
}
"""Per model: the pushed box's common names → the scene field."""

SCALE = "*"
"""Suffix of a key that scales the scenario's value."""


def split_key(key: str) -> tuple[str, bool]:
    """``"k1*"`` → ``("k1", True)``; ``"k1"`` → ``("k1", False)``."""
    return (key[: -len(SCALE)], True) if key.endswith(SCALE) else (key, False)


def _fields(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _coerce(key: str, current: Any, value: Any, scale: bool, broadcast: bool) -> Any:
    """``value`` checked against the type and shape of ``current`` (or ``current`` scaled).

    Raises:
        ParameterError: the value has another type or shape than the field.
    """
    if scale:
        if not _is_number(value) or not math.isfinite(float(value)):
            raise ParameterError(key + SCALE, f"is {value!r}", "a finite number (the factor)")
        if _is_number(current):
            return float(current) * float(value)
        if isinstance(current, tuple) and all(_is_number(v) for v in current):
            return tuple(float(v) * float(value) for v in current)
        raise ParameterError(key + SCALE, f"scales a {type(current).__name__}", "a numeric field")
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ParameterError(key, f"is {value!r}", "true or false")
        return value
    if isinstance(current, str):
        if not isinstance(value, str):
            raise ParameterError(key, f"is {value!r}", "a string")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(key, f"is {value!r}", "an integer")
        return value
    if isinstance(current, float):
        if not _is_number(value):
            raise ParameterError(key, f"is {value!r}", "a number")
        return float(value)
    if isinstance(current, tuple):
        n = len(current)
        if _is_number(value) and broadcast:
            return (float(value),) * n  # a per-joint gain: one number for every joint
        if not isinstance(value, list | tuple) or len(value) != n or not all(_is_number(v) for v in value):
            raise ParameterError(key, f"is {value!r}", f"a list of {n} numbers")
        return tuple(float(v) for v in value)
    if current is None:  # e.g. limits.tau_rate_max_Nm_per_s before validation
        return value
    raise ParameterError(key, f"is a {type(current).__name__} field", "a number, list, bool or string field")


def scene_field(model: str, key: str) -> str:
    """The scene field a key names on ``model`` (through :data:`SCENE_ALIASES`).

    Raises:
        ParameterError: no such field on that model's scene.
    """
    cls = FR3SceneParams if model == "fr3" else WMMSceneParams
    name = SCENE_ALIASES.get(model, {}).get(key, key)
    names = [f.name for f in dataclasses.fields(cls) if f.name != "no_obstacle"]
    if name not in names:
        aliases = ", ".join(SCENE_ALIASES.get(model, {}))
        extra = f"; aliases {aliases}" if aliases else ""
        raise ParameterError(f"scene.{key}", f"is not a field of {cls.__name__}", ", ".join(names) + extra)
    return name


def apply_scene(model: str, scene: SceneParams, overrides: Mapping[str, Any]) -> SceneParams:
    """``scene`` with ``overrides`` (keys as in the module docstring) applied."""
    changes: dict[str, Any] = {}
    current = _fields(scene)
    for key, value in overrides.items():
        bare, scale = split_key(key)
        name = scene_field(model, bare)
        changes[name] = _coerce(f"scene.{bare}", current[name], value, scale, broadcast=False)
    return dataclasses.replace(scene, **changes) if changes else scene


def param_keys(params: ControllerParams) -> list[str]:
    """Every overridable key of a parameter set (nested ones dotted: ``impedance.Br``)."""
    out: list[str] = []
    for name, value in _fields(params).items():
        if name in ("name", "dof"):
            continue
        if dataclasses.is_dataclass(value):
            out += [f"{name}.{sub}" for sub in _fields(value) if sub != "dof"]
        else:
            out.append(name)
    return out


def has_param(params: ControllerParams, key: str) -> bool:
    """Whether ``key`` (without a ``*``) names a field of ``params``."""
    return split_key(key)[0] in param_keys(params)


def apply_params(params: ControllerParams, overrides: Mapping[str, Any]) -> ControllerParams:
    """``params`` with ``overrides`` applied (every key must exist on ``params``).

    Raises:
        ParameterError: an unknown key (the message lists the keys that exist), or a value
            of another type or shape, or out of the parameter's range.
    """
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    keys = param_keys(params)
    for key, value in overrides.items():
        bare, scale = split_key(key)
        if bare not in keys:
            raise ParameterError(f"params.{bare}", f"is not a field of {params.name}", ", ".join(keys))
        if "." in bare:
            outer, inner = bare.split(".", 1)
            cur = getattr(getattr(params, outer), inner)
            nested.setdefault(outer, {})[inner] = _coerce(f"params.{bare}", cur, value, scale, broadcast=True)
        else:
            top[bare] = _coerce(f"params.{bare}", getattr(params, bare), value, scale, broadcast=True)
    for outer, changes in nested.items():
        top[outer] = dataclasses.replace(getattr(params, outer), **changes)
    return dataclasses.replace(params, **top) if top else params


def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {k: _jsonable(v) for k, v in _fields(value).items()}
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


CONFIG_VERSION = 1
"""Bumped when the meaning of a configuration changes (old hashes then no longer match)."""


def config_hash(
    scenario: str, scene: SceneParams, params: ControllerParams, duration_s: float, no_obstacle: bool
) -> str:
    """SHA-256 (hex, 16 digits) of a run's full configuration (scene, controller parameters,
    duration, the MuJoCo and numpy versions): what ``--resume`` compares."""
    doc = {
        "version": CONFIG_VERSION,
        "scenario": scenario,
        "scene": _jsonable(scene),
        "params": _jsonable(params),
        "duration_s": float(duration_s),
        "no_obstacle": bool(no_obstacle),
        # metrics are deterministic for one MuJoCo and numpy build: another build reruns
        "versions": {name: version(name) for name in ("mujoco", "numpy")},
    }
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
