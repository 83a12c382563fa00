"""Field readers and writers shared by the codec (private: use :mod:`rabic_contract.codec`).

Every reader raises :class:`~rabic_contract.errors.DecodeError` with one of
:data:`REJECT_REASONS`; nothing else escapes, whatever the input.
"""

from __future__ import annotations

import math
from typing import Any, Final, NoReturn

import msgpack
import numpy as np

from rabic_contract.errors import DecodeError, ParameterError
from rabic_contract.messages import SCHEMA_VERSION, TAU_SANITY_NM
from rabic_contract.robot import FloatArray

Buffer = bytes | bytearray | memoryview
"""What decoders accept (e.g. ``sample.payload.to_bytes()``)."""

MALFORMED: Final = "malformed"
KIND: Final = "kind"
VERSION: Final = "version"
MISSING: Final = "missing"
TYPE: Final = "type"
DOF: Final = "dof"
NON_FINITE: Final = "non_finite"
RANGE: Final = "range"
REJECT_REASONS: Final = (MALFORMED, KIND, VERSION, MISSING, TYPE, DOF, NON_FINITE, RANGE)
"""Every :attr:`DecodeError.reason` a decoder raises."""

F64: Final = np.dtype("<f8")
UINT64_MAX: Final = 2**64 - 1
MISSING_VALUE: Final = object()
WireMap = dict[Any, Any]


def unpack_map(data: Buffer, kind: str) -> WireMap:
    """Parse exactly one msgpack map and check its version and kind."""
    try:
        obj = msgpack.unpackb(data)
    except Exception as exc:  # msgpack raises ValueError/TypeError/... subclasses
        raise DecodeError(MALFORMED, f"{kind}: not one msgpack object ({exc})") from None
    if type(obj) is not dict:
        raise DecodeError(MALFORMED, f"{kind}: expected a msgpack map, got {type(obj).__name__}")
    version = obj.get("v", MISSING_VALUE)
    if type(version) is not int:
        fail_type(kind, "v", version, "uint")
    if version != SCHEMA_VERSION:
        raise DecodeError(VERSION, f"{kind}: schema version {version}, expected {SCHEMA_VERSION}")
    got = obj.get("kind", MISSING_VALUE)
    if type(got) is not str:
        fail_type(kind, "kind", got, "str")
    if got != kind:
        raise DecodeError(KIND, f"expected a {kind!r} message, got {got!r}")
    return obj


def fail_type(kind: str, key: str, value: object, expected: str) -> NoReturn:
    if value is MISSING_VALUE:
        raise DecodeError(MISSING, f"{kind}.{key} is missing")
    raise DecodeError(TYPE, f"{kind}.{key}: expected {expected}, got {type(value).__name__}")


def get_uint(m: WireMap, kind: str, key: str, *, positive: bool = False) -> int:
    x = m.get(key, MISSING_VALUE)
    if type(x) is not int:
        fail_type(kind, key, x, "uint")
    if x < 0 or (positive and x == 0):
        raise DecodeError(RANGE, f"{kind}.{key} = {x}, expected {'> 0' if positive else '>= 0'}")
    return int(x)


def get_float(m: WireMap, kind: str, key: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    x = m.get(key, MISSING_VALUE)
    t = type(x)
    if t is int:
        x = float(x)
    elif t is not float:
        fail_type(kind, key, x, "float")
    if not math.isfinite(x):
        raise DecodeError(NON_FINITE, f"{kind}.{key} = {x}")
    if not lo <= x <= hi:
        raise DecodeError(RANGE, f"{kind}.{key} = {x}, expected in [{lo}, {hi}]")
    return float(x)


def get_bool(m: WireMap, kind: str, key: str) -> bool:
    x = m.get(key, MISSING_VALUE)
    if type(x) is not bool:
        fail_type(kind, key, x, "bool")
    return bool(x)


def get_str(
    m: WireMap,
    kind: str,
    key: str,
    *,
    choices: tuple[str, ...] | None = None,
    nonempty: bool = False,
    default: str | None = None,
) -> str:
    x = m.get(key, MISSING_VALUE)
    if x is MISSING_VALUE and default is not None:
        return default
    if type(x) is not str:
        fail_type(kind, key, x, "str")
    if choices is not None and x not in choices:
        raise DecodeError(RANGE, f"{kind}.{key} = {x!r}, expected one of {choices}")
    if nonempty and not x:
        raise DecodeError(RANGE, f"{kind}.{key} is empty")
    return str(x)


def get_bin(m: WireMap, kind: str, key: str, n: int | None, *, optional: bool = False) -> bytes:
    """The raw bytes of a float64 array of ``n`` elements (``n=None``: any length).

    With ``optional``, an absent field or an empty bin returns ``b""``.
    """
    x = m.get(key, MISSING_VALUE)
    if type(x) is not bytes:
        if optional and x is MISSING_VALUE:
            return b""
        fail_type(kind, key, x, "bin (raw little-endian float64)")
    size = len(x)
    if optional and size == 0:
        return x
    if size % 8:
        raise DecodeError(TYPE, f"{kind}.{key}: {size} bytes is not a float64 array")
    if n is not None and size != 8 * n:
        raise DecodeError(DOF, f"{kind}.{key}: {size // 8} values, expected {n}")
    return x


def infer_dof(m: WireMap, kind: str, key: str, dof: int | None) -> int:
    """``dof`` if given, else the length of the array ``key``."""
    if dof is not None:
        if dof < 1:
            raise ParameterError("dof", f"got {dof}", "an integer >= 1")
        return dof
    n = len(get_bin(m, kind, key, None)) // 8
    if n < 1:
        raise DecodeError(DOF, f"{kind}.{key} is empty")
    return n


def checked_floats(raw: bytes, kind: str, fields: tuple[str, ...], sizes: tuple[int, ...]) -> FloatArray:
    """Concatenated float64 values of several fields, checked finite."""
    values = np.frombuffer(raw, dtype=F64)
    if not np.isfinite(values).all():  # one check for all fields; find the culprit if any
        start = 0
        for name, size in zip(fields, sizes, strict=True):
            if not np.isfinite(values[start : start + size]).all():
                raise DecodeError(NON_FINITE, f"{kind}.{name} holds NaN or inf")
            start += size
    return values


def check_tau(tau: FloatArray, kind: str, what: str) -> None:
    """Reject absurd torques; ``tau`` is already known to be finite."""
    if tau.size and max(map(abs, tau.tolist())) > TAU_SANITY_NM:
        raise DecodeError(RANGE, f"{kind}.{what}: |torque| {np.abs(tau).max():.4g} Nm > {TAU_SANITY_NM:g} Nm")


STATE_JOINT_ARRAYS: Final = (
    "q_rad",
    "dq_rad_per_s",
    "tau_cmd_Nm",
    "tau_measured_Nm",
    "tau_ext_Nm",
)
STATE_ARRAYS: Final = (*STATE_JOINT_ARRAYS, "pose_ee")


def f64_bytes(a: object, shape: tuple[int, ...], name: str) -> bytes:
    arr = np.asarray(a, dtype=F64)
    if arr.shape != shape:
        raise ParameterError(name, f"shape {arr.shape}", f"a float array of shape {shape}")
    return arr.tobytes()


def header(kind: str, seq: int, t_send_ns: int) -> WireMap:
    return {"v": SCHEMA_VERSION, "kind": kind, "seq": seq, "t_send_ns": t_send_ns}


def pack(m: WireMap) -> bytes:
    out: bytes = msgpack.packb(m)
    return out
