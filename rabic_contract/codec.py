"""msgpack encoders and decoders of the wire messages, and the receivers' reject counter.

Decoders are the validators: each returns a message of :mod:`rabic_contract.messages` or
raises :class:`~rabic_contract.errors.DecodeError` with one of :data:`REJECT_REASONS` —
never another exception type, whatever the input bytes. Encoders check structure (array
shapes, enumerations they need to lay out the bytes), not values: a state holding NaN
encodes, and its receiver rejects it with ``"non_finite"`` and counts it.

The 1 kHz messages have reusable encoders (:class:`StateEncoder`, :class:`CommandEncoder`)
that prepare the fixed parts of the msgpack map once and overwrite only the values. Their
output is ordinary msgpack and decodes exactly like the generic encoders' output. The
controller reads its robot's states with :class:`StateDecoder`, which reads that layout
with one ``struct`` call and hands anything else to :func:`decode_state` (the same
message, or the same error, either way).

The byte layout is specified in ``docs/protocol.md``.
"""

from __future__ import annotations

import math
import struct
import threading
from typing import Final

import numpy as np

from rabic_contract._fields import (
    DOF,
    F64,
    KIND,
    MALFORMED,
    MISSING,
    MISSING_VALUE,
    NON_FINITE,
    RANGE,
    REJECT_REASONS,
    STATE_ARRAYS,
    STATE_JOINT_ARRAYS,
    TYPE,
    VERSION,
    Buffer,
    WireMap,
    check_tau,
    checked_floats,
    f64_bytes,
    fail_type,
    get_bin,
    get_bool,
    get_float,
    get_str,
    get_uint,
    header,
    infer_dof,
    pack,
    unpack_map,
)
from rabic_contract._fixed import CommandEncoder, StateEncoder
from rabic_contract.clock import LatencySummary
from rabic_contract.errors import DecodeError, ParameterError
from rabic_contract.keys import validate_robot_id
from rabic_contract.messages import (
    CONTROLLER_KINDS,
    CONTROLLER_RABIC,
    KIND_COMMAND,
    KIND_CONTROL,
    KIND_CONTROL_REPLY,
    KIND_HEALTH,
    KIND_META,
    KIND_STATE,
    KIND_TELEMETRY,
    POSE_SIZE,
    TAU_SANITY_NM,
    VERB_SWITCH_CONTROLLER,
    VERBS,
    CommandMsg,
    ControlMsg,
    ControlReply,
    HealthMsg,
    MetaMsg,
    StateMsg,
    TelemetryMsg,
)
from rabic_contract.robot import MODES, FloatArray, RobotMeta, RobotState

__all__ = [
    "DOF",
    "KIND",
    "MALFORMED",
    "MISSING",
    "NON_FINITE",
    "RANGE",
    "REJECT_REASONS",
    "TYPE",
    "VERSION",
    "Buffer",
    "CommandDecoder",
    "CommandEncoder",
    "RejectCounter",
    "StateDecoder",
    "StateEncoder",
    "decode_command",
    "decode_control",
    "decode_control_reply",
    "decode_health",
    "decode_meta",
    "decode_state",
    "decode_telemetry",
    "encode_command",
    "encode_control",
    "encode_control_reply",
    "encode_health",
    "encode_meta",
    "encode_state",
    "encode_telemetry",
]


class RejectCounter:
    """Counts rejected messages by reason (``reason → count``) and in total.

    Receivers feed it the :class:`DecodeError` of every rejected message, and may add
    their own reasons (the robot counts ``"lease"`` for commands from a non-holder).
    Thread-safe: a receiver counts on several threads at once (the robot: commands on
    Zenoh's network thread, control puts and queries on Python threads of their own), and
    ``counts[key] = counts.get(key, 0) + 1`` unlocked loses counts when the interpreter
    switches threads inside it. Only rejections take the lock: the good path never does.

    Attributes:
        counts: rejections per reason (only reasons seen so far); read it from one thread
            only once the others are done, else use :meth:`snapshot`.
        total: all rejections.
    """

    __slots__ = ("_lock", "counts", "total")

    def __init__(self) -> None:
        """An empty counter."""
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self.total = 0

    def add(self, reason: str | DecodeError) -> None:
        """Count one rejection, given its reason or the decode error itself."""
        key = reason.reason if isinstance(reason, DecodeError) else reason
        with self._lock:
            self.counts[key] = self.counts.get(key, 0) + 1
            self.total += 1

    def __getitem__(self, reason: str) -> int:
        """Rejections for ``reason`` (0 if never seen)."""
        return self.counts.get(reason, 0)

    def snapshot(self) -> dict[str, int]:
        """A copy of :attr:`counts` (e.g. for a health message)."""
        with self._lock:
            return dict(self.counts)

    def clear(self) -> None:
        """Reset every count to zero."""
        with self._lock:
            self.counts.clear()
            self.total = 0


# ---------------------------------------------------------------- state


_DOUBLE_MAX: Final = float(np.finfo(np.float64).max)
_bounds_cache: dict[int, FloatArray] = {}


def _state_bounds(n: int) -> FloatArray:
    """Per-value bound on ``|x|`` of a state's arrays (in wire order) for one check.

    ``|x| <= bound`` is false for NaN and inf (the bound is finite) and for a torque above
    :data:`TAU_SANITY_NM`; the rare failure is then diagnosed field by field.
    """
    bounds = _bounds_cache.get(n)
    if bounds is None:
        bounds = np.full(5 * n + POSE_SIZE, _DOUBLE_MAX)
        bounds[2 * n : 5 * n] = TAU_SANITY_NM  # tau_cmd, tau_measured, tau_ext
        bounds.flags.writeable = False
        _bounds_cache[n] = bounds
    return bounds


def _state_of(
    values: FloatArray,
    n: int,
    tick: int,
    time_s: float,
    contact_force_N: float,
    mode: str,
    reflex: bool,
    torque_limited: bool,
    success_rate: float,
) -> RobotState:
    """The decoded state; ``values``: its arrays in wire order, views of one buffer."""
    return RobotState(
        dof=n,
        tick=tick,
        time_s=time_s,
        q_rad=values[0:n],
        dq_rad_per_s=values[n : 2 * n],
        tau_cmd_Nm=values[2 * n : 3 * n],
        tau_measured_Nm=values[3 * n : 4 * n],
        tau_ext_Nm=values[4 * n : 5 * n],
        pose_ee=values[5 * n :],
        contact_force_N=contact_force_N,
        mode=mode,
        reflex=reflex,
        torque_limited=torque_limited,
        success_rate=success_rate,
    )


def decode_state(data: Buffer, dof: int | None = None) -> StateMsg:
    """Decode a ``state`` message.

    Args:
        data: the payload.
        dof: expected number of joints; ``None`` takes it from ``q_rad``.

    Returns:
        The message; its arrays are read-only views of one buffer.

    Raises:
        DecodeError: the payload does not match the contract.
    """
    m = unpack_map(data, KIND_STATE)
    seq = get_uint(m, KIND_STATE, "seq")
    t_send_ns = get_uint(m, KIND_STATE, "t_send_ns")
    robot_id = get_str(m, KIND_STATE, "robot_id", nonempty=True)
    tick = get_uint(m, KIND_STATE, "tick")
    time_s = get_float(m, KIND_STATE, "time_s", lo=0.0)
    n = infer_dof(m, KIND_STATE, "q_rad", dof)
    raw = b"".join(
        [get_bin(m, KIND_STATE, k, n) for k in STATE_JOINT_ARRAYS]
        + [get_bin(m, KIND_STATE, "pose_ee", POSE_SIZE)]
    )
    values = np.frombuffer(raw, dtype=F64)
    if not (np.abs(values) <= _state_bounds(n)).all():  # NaN, inf or an absurd torque
        checked_floats(raw, KIND_STATE, STATE_ARRAYS, (n, n, n, n, n, POSE_SIZE))
        for i, name in enumerate(STATE_JOINT_ARRAYS[2:], start=2):
            check_tau(values[i * n : (i + 1) * n], KIND_STATE, name)
    state = _state_of(
        values,
        n,
        tick,
        time_s,
        get_float(m, KIND_STATE, "contact_force_N", lo=0.0),
        get_str(m, KIND_STATE, "mode", choices=MODES),
        get_bool(m, KIND_STATE, "reflex"),
        get_bool(m, KIND_STATE, "torque_limited"),
        get_float(m, KIND_STATE, "success_rate", lo=0.0, hi=1.0),
    )
    return StateMsg(robot_id=robot_id, seq=seq, t_send_ns=t_send_ns, state=state)


class StateDecoder:
    """:func:`decode_state` for one robot's states, several times cheaper on the layout its
    :class:`StateEncoder` writes (the 1 kHz path of the controller).

    A payload with exactly that layout (this robot id and dof, every key, type tag and size
    where the encoder puts them) is read with one ``struct`` call and checked value by
    value as :func:`decode_state` checks it; the message is then the one
    :func:`decode_state` returns. Any other payload (another encoder's, a malformed one, a
    value out of range) goes to :func:`decode_state` itself, which returns the same message
    or raises the same :class:`~rabic_contract.errors.DecodeError`: the fast path only ever
    accepts what the generic decoder accepts.
    """

    __slots__ = ("_fixed", "_floats", "_modes", "_n", "_size", "_struct", "dof", "robot_id")

    def __init__(self, robot_id: str, dof: int) -> None:
        """Learn the layout of ``StateEncoder(robot_id, dof)``.

        Raises:
            ParameterError: invalid robot id or dof.
        """
        enc = StateEncoder(robot_id, dof)
        self.robot_id = robot_id
        self.dof = dof
        template = bytes(enc._buf)
        off = enc._off
        sizes = {"seq": 8, "t_send_ns": 8, "tick": 8, "time_s": 8, "contact_force_N": 8, "success_rate": 8}
        sizes |= {"reflex": 1, "torque_limited": 1, "pose_ee": 8 * POSE_SIZE}
        sizes |= {k: 8 * dof for k in STATE_JOINT_ARRAYS}
        codes = {"seq": "Q", "t_send_ns": "Q", "tick": "Q", "reflex": "B", "torque_limited": "B"}
        codes |= {"time_s": "d", "contact_force_N": "d", "success_rate": "d"}
        self._struct, self._fixed = _layout_reader(template, off, sizes, codes)
        # the arrays' values as Python floats, for their checks (little-endian float64)
        fmt, at = ["<"], 0
        for key in sorted(STATE_ARRAYS, key=lambda k: off[k]):
            fmt.append(f"{off[key] - at}x{sizes[key] // 8}d")
            at = off[key] + sizes[key]
        self._floats = struct.Struct("".join(fmt))
        self._size = len(template)
        self._n = dof
        self._modes = {tail: mode for mode, tail in enc._tails.items()}  # "mode": the map's last entry

    def decode(self, data: bytes) -> StateMsg:
        """The ``state`` in ``data`` (as :func:`decode_state` with this dof).

        Raises:
            DecodeError: the payload does not match the contract.
        """
        mode = self._modes.get(data[self._size :]) if len(data) > self._size else None
        if mode is None:
            return decode_state(data, self._n)
        v = self._struct.unpack_from(data)
        # (fixed, seq, fixed, t_send_ns, fixed, tick, fixed, time_s, fixed, 5 arrays and pose_ee
        # between fixed runs, fixed, contact_force_N, fixed, reflex, fixed, torque_limited,
        # fixed, success_rate, fixed)
        if v[::2] != self._fixed:
            return decode_state(data, self._n)
        seq, t_send_ns, tick, time_s = v[1], v[3], v[5], v[7]
        force, reflex, limited, rate = v[21], v[23], v[25], v[27]
        if not (
            0.0 <= time_s <= _DOUBLE_MAX
            and 0.0 <= force <= _DOUBLE_MAX
            and 0.0 <= rate <= 1.0
            and reflex in _BOOL_BYTES
            and limited in _BOOL_BYTES
        ):
            return decode_state(data, self._n)
        n = self._n
        floats = self._floats.unpack_from(data)
        if not _finite_with_sane_torques(floats, floats[2 * n : 5 * n]):
            return decode_state(data, n)  # which says which value
        values = np.frombuffer(b"".join(v[9:21:2]), dtype=F64)
        state = _state_of(values, n, tick, time_s, force, mode, reflex == 0xC3, limited == 0xC3, rate)
        return StateMsg(robot_id=self.robot_id, seq=seq, t_send_ns=t_send_ns, state=state)


def _finite_with_sane_torques(values: tuple[float, ...], torques: tuple[float, ...]) -> bool:
    """Whether every value is finite and every torque within ±:data:`TAU_SANITY_NM`, in
    Python floats (the fixed-layout decoders' check; after an idle gap several times cheaper
    than numpy's on a few values): a NaN or inf makes the sum non-finite (so does an
    overflow of finite values: False, and the generic decoder then accepts them), and with
    every value finite, max and min bound the torques."""
    total = sum(values)
    return total - total == 0.0 and max(torques) <= TAU_SANITY_NM and min(torques) >= -TAU_SANITY_NM


_BOOL_BYTES: Final = (0xC2, 0xC3)
"""msgpack's false and true."""


def _layout_reader(
    template: bytes, offsets: dict[str, int], sizes: dict[str, int], codes: dict[str, str]
) -> tuple[struct.Struct, tuple[bytes, ...]]:
    """A ``struct`` that reads a fixed-layout message (:mod:`rabic_contract._fixed`) in one
    call, and the template's fixed runs it must find: its items alternate a fixed run (even
    indices, to compare with the runs returned) and a value (odd indices), in byte order.

    Args:
        template: an encoder's buffer.
        offsets, sizes: each value's offset and size in it [bytes].
        codes: a value's ``struct`` code (big-endian msgpack scalars); a value without one
            is read as raw bytes (the little-endian float64 arrays).
    """
    fmt, fixed, at = [">"], [], 0
    for key in sorted(sizes, key=lambda k: offsets[k]):
        fmt.append(f"{offsets[key] - at}s{codes.get(key, f'{sizes[key]}s')}")
        fixed.append(template[at : offsets[key]])
        at = offsets[key] + sizes[key]
    fmt.append(f"{len(template) - at}s")
    fixed.append(template[at:])
    return struct.Struct("".join(fmt)), tuple(fixed)


def encode_state(msg: StateMsg) -> bytes:
    """Encode a ``state`` message (generic path; see :class:`StateEncoder` for 1 kHz).

    Raises:
        ParameterError: an array has the wrong shape or the mode is unknown.
    """
    s = msg.state
    n = s.dof
    if s.mode not in MODES:
        raise ParameterError("state.mode", f"got {s.mode!r}", f"one of {MODES}")
    m = header(KIND_STATE, msg.seq, msg.t_send_ns)
    m["robot_id"] = msg.robot_id
    m["tick"] = s.tick
    m["time_s"] = float(s.time_s)
    for key in STATE_JOINT_ARRAYS:
        m[key] = f64_bytes(getattr(s, key), (n,), f"state.{key}")
    m["pose_ee"] = f64_bytes(s.pose_ee, (POSE_SIZE,), "state.pose_ee")
    m["contact_force_N"] = float(s.contact_force_N)
    m["mode"] = s.mode
    m["reflex"] = bool(s.reflex)
    m["torque_limited"] = bool(s.torque_limited)
    m["success_rate"] = float(s.success_rate)
    return pack(m)


# ---------------------------------------------------------------- command


def decode_command(data: Buffer, dof: int) -> CommandMsg:
    """Decode a ``command`` message.

    Args:
        data: the payload.
        dof: the robot's number of joints; ``tau_Nm`` must have this length.

    Raises:
        DecodeError: the payload does not match the contract.
    """
    m = unpack_map(data, KIND_COMMAND)
    n = infer_dof(m, KIND_COMMAND, "tau_Nm", dof)
    seq = get_uint(m, KIND_COMMAND, "seq")
    t_send_ns = get_uint(m, KIND_COMMAND, "t_send_ns")
    controller_id = get_str(m, KIND_COMMAND, "controller_id", nonempty=True)
    state_seq = get_uint(m, KIND_COMMAND, "state_seq")
    raw = get_bin(m, KIND_COMMAND, "tau_Nm", n)
    tau = np.frombuffer(raw, dtype=F64)
    if not (np.abs(tau) <= TAU_SANITY_NM).all():  # NaN, inf or an absurd torque
        checked_floats(raw, KIND_COMMAND, ("tau_Nm",), (n,))
        check_tau(tau, KIND_COMMAND, "tau_Nm")
    return CommandMsg(
        controller_id=controller_id, seq=seq, t_send_ns=t_send_ns, state_seq=state_seq, tau_Nm=tau
    )


class CommandDecoder:
    """:func:`decode_command` for one controller's commands, cheaper on the layout its
    :class:`CommandEncoder` writes (the robot's 1 kHz path): as :class:`StateDecoder`, that
    layout is read with one ``struct`` call and checked as :func:`decode_command` checks it;
    any other payload goes to :func:`decode_command` itself (the same message, or the same
    error)."""

    __slots__ = ("_fixed", "_floats", "_n", "_size", "_struct", "controller_id", "dof")

    def __init__(self, controller_id: str, dof: int) -> None:
        """Learn the layout of ``CommandEncoder(controller_id, dof)``.

        Raises:
            ParameterError: empty id or invalid dof.
        """
        enc = CommandEncoder(controller_id, dof)
        self.controller_id = controller_id
        self.dof = dof
        template = bytes(enc._buf)
        off = {"seq": enc._o_seq, "t_send_ns": enc._o_t, "state_seq": enc._o_state_seq}
        off["tau_Nm"] = len(template) - 8 * dof  # the map's last value
        sizes = {"seq": 8, "t_send_ns": 8, "state_seq": 8, "tau_Nm": 8 * dof}
        codes = {"seq": "Q", "t_send_ns": "Q", "state_seq": "Q"}  # tau_Nm: raw bytes
        self._struct, self._fixed = _layout_reader(template, off, sizes, codes)
        self._floats = struct.Struct(f"<{off['tau_Nm']}x{dof}d")  # τ as Python floats, for its check
        self._size = len(template)
        self._n = dof

    def decode(self, data: bytes) -> CommandMsg:
        """The ``command`` in ``data`` (as :func:`decode_command` with this dof).

        Raises:
            DecodeError: the payload does not match the contract.
        """
        if len(data) != self._size:
            return decode_command(data, self._n)
        # (fixed, seq, fixed, t_send_ns, fixed, state_seq, fixed, tau, fixed)
        v = self._struct.unpack_from(data)
        if v[::2] != self._fixed:
            return decode_command(data, self._n)
        floats = self._floats.unpack_from(data)
        if not _finite_with_sane_torques(floats, floats):
            return decode_command(data, self._n)  # which says which value
        tau = np.frombuffer(v[7], dtype=F64)
        return CommandMsg(
            controller_id=self.controller_id, seq=v[1], t_send_ns=v[3], state_seq=v[5], tau_Nm=tau
        )


def encode_command(msg: CommandMsg) -> bytes:
    """Encode a ``command`` message (generic path; see :class:`CommandEncoder` for 1 kHz).

    Raises:
        ParameterError: ``tau_Nm`` is not a 1-D array.
    """
    m = header(KIND_COMMAND, msg.seq, msg.t_send_ns)
    m["controller_id"] = msg.controller_id
    m["state_seq"] = msg.state_seq
    tau = np.asarray(msg.tau_Nm)
    m["tau_Nm"] = f64_bytes(tau, (tau.size,), "command.tau_Nm")
    return pack(m)


# ---------------------------------------------------------------- telemetry

_TELEMETRY_REQUIRED: Final = ("theta_d_rad", "e_rad", "tau_Nm")
_TELEMETRY_RABIC: Final = ("theta_r_rad", "xi1", "xi2", "z", "psi_hat")


def decode_telemetry(data: Buffer, dof: int | None = None) -> TelemetryMsg:
    """Decode a ``telemetry`` message.

    Args:
        data: the payload.
        dof: expected number of joints; ``None`` takes it from ``theta_d_rad``.

    Raises:
        DecodeError: the payload does not match the contract (for ``controller="rabic"``
            the RABIC-only arrays are required).
    """
    kind = KIND_TELEMETRY
    m = unpack_map(data, kind)
    seq = get_uint(m, kind, "seq")
    t_send_ns = get_uint(m, kind, "t_send_ns")
    controller_id = get_str(m, kind, "controller_id", nonempty=True)
    controller = get_str(m, kind, "controller", choices=CONTROLLER_KINDS)
    params_name = get_str(m, kind, "params")
    tick = get_uint(m, kind, "tick")
    time_s = get_float(m, kind, "time_s", lo=0.0)
    n = infer_dof(m, kind, "theta_d_rad", dof)
    optional = controller != CONTROLLER_RABIC
    names: list[str] = []
    parts: list[bytes] = []
    sizes: list[int] = []
    for key in (*_TELEMETRY_REQUIRED, *_TELEMETRY_RABIC):
        raw = get_bin(m, kind, key, n, optional=optional and key in _TELEMETRY_RABIC)
        if raw:
            names.append(key)
            parts.append(raw)
            sizes.append(n)
    raw_phi = get_bin(m, kind, "phi_hat", None, optional=optional)
    if not raw_phi and not optional:
        raise DecodeError(DOF, f"{kind}.phi_hat is empty, expected {n} x n_terms values")
    n_terms = 0
    if raw_phi:
        n_terms = get_uint(m, kind, "n_terms", positive=True)
        if len(raw_phi) != 8 * n * n_terms:
            raise DecodeError(DOF, f"{kind}.phi_hat: {len(raw_phi) // 8} values, expected {n} x {n_terms}")
        names.append("phi_hat")
        parts.append(raw_phi)
        sizes.append(n * n_terms)
    values = checked_floats(b"".join(parts), kind, tuple(names), tuple(sizes))
    arrays: dict[str, FloatArray] = {}
    start = 0
    for name, size in zip(names, sizes, strict=True):
        arrays[name] = values[start : start + size]
        start += size
    check_tau(arrays["tau_Nm"], kind, "tau_Nm")
    phi = arrays.get("phi_hat")
    return TelemetryMsg(
        controller_id=controller_id,
        seq=seq,
        t_send_ns=t_send_ns,
        controller=controller,
        params_name=params_name,
        tick=tick,
        time_s=time_s,
        theta_d_rad=arrays["theta_d_rad"],
        e_rad=arrays["e_rad"],
        tau_Nm=arrays["tau_Nm"],
        theta_r_rad=arrays.get("theta_r_rad"),
        xi1=arrays.get("xi1"),
        xi2=arrays.get("xi2"),
        z=arrays.get("z"),
        phi_hat=None if phi is None else phi.reshape(n, n_terms),
        psi_hat=arrays.get("psi_hat"),
    )


def encode_telemetry(msg: TelemetryMsg) -> bytes:
    """Encode a ``telemetry`` message; ``None`` arrays are left out.

    Raises:
        ParameterError: an array has the wrong shape or the controller kind is unknown.
    """
    if msg.controller not in CONTROLLER_KINDS:
        raise ParameterError("controller", f"got {msg.controller!r}", f"one of {CONTROLLER_KINDS}")
    n = msg.dof
    m = header(KIND_TELEMETRY, msg.seq, msg.t_send_ns)
    m["controller_id"] = msg.controller_id
    m["controller"] = msg.controller
    m["params"] = msg.params_name
    m["tick"] = msg.tick
    m["time_s"] = float(msg.time_s)
    for key in _TELEMETRY_REQUIRED:
        m[key] = f64_bytes(getattr(msg, key), (n,), f"telemetry.{key}")
    for key in _TELEMETRY_RABIC:
        value = getattr(msg, key)
        if value is not None:
            m[key] = f64_bytes(value, (n,), f"telemetry.{key}")
    if msg.phi_hat is not None:
        phi = np.asarray(msg.phi_hat, dtype=F64)
        if phi.ndim != 2 or phi.shape[0] != n or phi.shape[1] < 1:
            raise ParameterError("telemetry.phi_hat", f"shape {phi.shape}", f"({n}, n_terms >= 1)")
        m["n_terms"] = int(phi.shape[1])
        m["phi_hat"] = np.ascontiguousarray(phi).tobytes()  # row-major: [j, k] at j*n_terms+k
    return pack(m)


# ---------------------------------------------------------------- health

_SUMMARY_KEYS: Final = ("p50", "p90", "p99", "p999", "max")


def _summary(m: WireMap, kind: str, key: str) -> LatencySummary:
    x = m.get(key, MISSING_VALUE)
    if type(x) is not dict:
        fail_type(kind, key, x, "map")
    where = f"{kind}.{key}"
    count = get_uint(x, where, "count")
    p50, p90, p99, p999, pmax = (get_float(x, where, k, lo=0.0) for k in _SUMMARY_KEYS)
    return LatencySummary(count, p50, p90, p99, p999, pmax)


def _summary_map(s: LatencySummary) -> WireMap:
    return {
        "count": s.count,
        "p50": float(s.p50_us),
        "p90": float(s.p90_us),
        "p99": float(s.p99_us),
        "p999": float(s.p999_us),
        "max": float(s.max_us),
    }


_SR_RECENT, _RUN_RECENT = "success_rate_min_recent", "consecutive_misses_max_recent"
"""``health``'s optional fields (absent from robots that do not send them)."""


def decode_health(data: Buffer) -> HealthMsg:
    """Decode a ``health`` message.

    Raises:
        DecodeError: the payload does not match the contract.
    """
    kind = KIND_HEALTH
    m = unpack_map(data, kind)
    rejected = m.get("rejected", MISSING_VALUE)
    if type(rejected) is not dict:
        fail_type(kind, "rejected", rejected, "map str -> uint")
    for reason in rejected:
        if type(reason) is not str:
            raise DecodeError(TYPE, f"{kind}.rejected: key {reason!r} is not a str")
        get_uint(rejected, f"{kind}.rejected", reason)
    return HealthMsg(
        robot_id=get_str(m, kind, "robot_id", nonempty=True),
        seq=get_uint(m, kind, "seq"),
        t_send_ns=get_uint(m, kind, "t_send_ns"),
        tick=get_uint(m, kind, "tick"),
        cycles=get_uint(m, kind, "cycles"),
        misses=get_uint(m, kind, "misses"),
        stale=get_uint(m, kind, "stale"),
        rejected=dict(rejected),
        consecutive_misses=get_uint(m, kind, "consecutive_misses"),
        consecutive_misses_max=get_uint(m, kind, "consecutive_misses_max"),
        success_rate=get_float(m, kind, "success_rate", lo=0.0, hi=1.0),
        success_rate_min=get_float(m, kind, "success_rate_min", lo=0.0, hi=1.0),
        rtt_us=_summary(m, kind, "rtt_us"),
        jitter_us=_summary(m, kind, "jitter_us"),
        reflex=get_bool(m, kind, "reflex"),
        reflex_reason=get_str(m, kind, "reflex_reason"),
        mode=get_str(m, kind, "mode", choices=MODES),
        lease_holder=get_str(m, kind, "lease_holder"),
        success_rate_min_recent=get_float(m, kind, _SR_RECENT, lo=0.0, hi=1.0) if _SR_RECENT in m else None,
        consecutive_misses_max_recent=get_uint(m, kind, _RUN_RECENT) if _RUN_RECENT in m else None,
    )


def encode_health(msg: HealthMsg) -> bytes:
    """Encode a ``health`` message."""
    m = header(KIND_HEALTH, msg.seq, msg.t_send_ns)
    m.update(
        robot_id=msg.robot_id,
        tick=msg.tick,
        cycles=msg.cycles,
        misses=msg.misses,
        stale=msg.stale,
        rejected=dict(msg.rejected),
        consecutive_misses=msg.consecutive_misses,
        consecutive_misses_max=msg.consecutive_misses_max,
        success_rate=float(msg.success_rate),
        success_rate_min=float(msg.success_rate_min),
        rtt_us=_summary_map(msg.rtt_us),
        jitter_us=_summary_map(msg.jitter_us),
        reflex=bool(msg.reflex),
        reflex_reason=msg.reflex_reason,
        mode=msg.mode,
        lease_holder=msg.lease_holder,
    )
    if msg.success_rate_min_recent is not None:
        m["success_rate_min_recent"] = float(msg.success_rate_min_recent)
    if msg.consecutive_misses_max_recent is not None:
        m["consecutive_misses_max_recent"] = msg.consecutive_misses_max_recent
    return pack(m)


# ---------------------------------------------------------------- control


def _check_verb_arg(verb: str, arg: str) -> str | None:
    """Problem with a verb/argument pair, or ``None`` if fine."""
    if verb not in VERBS:
        return f"verb {verb!r} is not one of {VERBS}"
    if verb == VERB_SWITCH_CONTROLLER:
        if arg not in CONTROLLER_KINDS:
            return f"switch_controller needs arg in {CONTROLLER_KINDS}, got {arg!r}"
    elif arg:
        return f"verb {verb!r} takes no arg, got {arg!r}"
    return None


def decode_control(data: Buffer) -> ControlMsg:
    """Decode a ``control`` request (payload of a query, or a put).

    Raises:
        DecodeError: the payload does not match the contract (unknown verb or bad
            argument: ``"range"``).
    """
    kind = KIND_CONTROL
    m = unpack_map(data, kind)
    seq = get_uint(m, kind, "seq")
    t_send_ns = get_uint(m, kind, "t_send_ns")
    sender_id = get_str(m, kind, "sender_id", nonempty=True)
    verb = get_str(m, kind, "verb")
    arg = get_str(m, kind, "arg", default="")
    problem = _check_verb_arg(verb, arg)
    if problem is not None:
        raise DecodeError(RANGE, f"{kind}: {problem}")
    return ControlMsg(sender_id=sender_id, seq=seq, t_send_ns=t_send_ns, verb=verb, arg=arg)


def encode_control(msg: ControlMsg) -> bytes:
    """Encode a ``control`` request.

    Raises:
        ParameterError: unknown verb, or an argument the verb does not take.
    """
    problem = _check_verb_arg(msg.verb, msg.arg)
    if problem is not None:
        raise ParameterError("control", problem, f"verbs {VERBS}; arg only for switch_controller")
    m = header(KIND_CONTROL, msg.seq, msg.t_send_ns)
    m.update(sender_id=msg.sender_id, verb=msg.verb, arg=msg.arg)
    return pack(m)


def decode_control_reply(data: Buffer) -> ControlReply:
    """Decode a ``control_reply``.

    Raises:
        DecodeError: the payload does not match the contract.
    """
    kind = KIND_CONTROL_REPLY
    m = unpack_map(data, kind)
    return ControlReply(
        responder_id=get_str(m, kind, "responder_id", nonempty=True),
        seq=get_uint(m, kind, "seq"),
        t_send_ns=get_uint(m, kind, "t_send_ns"),
        request_seq=get_uint(m, kind, "request_seq"),
        verb=get_str(m, kind, "verb", choices=VERBS),
        ok=get_bool(m, kind, "ok"),
        reason=get_str(m, kind, "reason"),
        lease_holder=get_str(m, kind, "lease_holder"),
    )


def encode_control_reply(msg: ControlReply) -> bytes:
    """Encode a ``control_reply``."""
    m = header(KIND_CONTROL_REPLY, msg.seq, msg.t_send_ns)
    m.update(
        responder_id=msg.responder_id,
        request_seq=msg.request_seq,
        verb=msg.verb,
        ok=bool(msg.ok),
        reason=msg.reason,
        lease_holder=msg.lease_holder,
    )
    return pack(m)


# ---------------------------------------------------------------- meta

_META_ARRAYS: Final = (
    "tau_max_Nm",
    "tau_rate_max_Nm_per_s",
    "q_min_rad",
    "q_max_rad",
    "dq_max_rad_per_s",
)


def _meta_array(m: WireMap, key: str, n: int) -> FloatArray:
    values = np.frombuffer(get_bin(m, KIND_META, key, n), dtype=F64)
    if np.isnan(values).any():
        raise DecodeError(NON_FINITE, f"meta.{key} holds NaN")
    return values


def decode_meta(data: Buffer) -> MetaMsg:
    """Decode a ``meta`` reply.

    Infinite limits are allowed where they mean "none" (``tau_rate_max_Nm_per_s`` and
    ``dq_max_rad_per_s`` may be ``+inf``; ``q_min_rad``/``q_max_rad`` may be ``∓inf``);
    NaN never is.

    Raises:
        DecodeError: the payload does not match the contract.
    """
    kind = KIND_META
    m = unpack_map(data, kind)
    seq = get_uint(m, kind, "seq")
    t_send_ns = get_uint(m, kind, "t_send_ns")
    robot_id = get_str(m, kind, "robot_id")
    try:
        validate_robot_id(robot_id)
    except ParameterError as exc:
        raise DecodeError(RANGE, f"{kind}.robot_id: {exc}") from None
    n = get_uint(m, kind, "dof", positive=True)
    names = m.get("joint_names", MISSING_VALUE)
    if type(names) is not list or not all(type(x) is str for x in names):
        fail_type(kind, "joint_names", names, "array of str")
    if len(names) != n:
        raise DecodeError(DOF, f"{kind}.joint_names: {len(names)} names, expected {n}")
    tau_max, rate_max, q_min, q_max, dq_max = (_meta_array(m, k, n) for k in _META_ARRAYS)
    if not np.isfinite(tau_max).all():
        raise DecodeError(NON_FINITE, f"{kind}.tau_max_Nm must be finite")
    if not ((tau_max > 0) & (tau_max <= TAU_SANITY_NM)).all():
        raise DecodeError(RANGE, f"{kind}.tau_max_Nm must lie in (0, {TAU_SANITY_NM:g}]")
    if not ((rate_max > 0).all() and (dq_max > 0).all()):
        raise DecodeError(RANGE, f"{kind}: rate and velocity limits must be > 0")
    if not ((q_min <= q_max) & (q_min < math.inf) & (q_max > -math.inf)).all():
        raise DecodeError(RANGE, f"{kind}: need q_min_rad <= q_max_rad, q_min < inf, q_max > -inf")
    meta = RobotMeta(
        robot_id=robot_id,
        model=get_str(m, kind, "model"),
        joint_names=tuple(names),
        tau_max_Nm=tuple(tau_max.tolist()),
        tau_rate_max_Nm_per_s=tuple(rate_max.tolist()),
        q_min_rad=tuple(q_min.tolist()),
        q_max_rad=tuple(q_max.tolist()),
        dq_max_rad_per_s=tuple(dq_max.tolist()),
        period_ns=get_uint(m, kind, "period_ns", positive=True),
        gravity_compensated=get_bool(m, kind, "gravity_compensated"),
        model_hash=get_str(m, kind, "model_hash"),
        scene=get_str(m, kind, "scene"),
    )
    return MetaMsg(seq=seq, t_send_ns=t_send_ns, meta=meta)


def encode_meta(msg: MetaMsg) -> bytes:
    """Encode a ``meta`` reply.

    Raises:
        ParameterError: a limit tuple's length differs from ``dof``.
    """
    meta = msg.meta
    n = meta.dof
    m = header(KIND_META, msg.seq, msg.t_send_ns)
    m.update(
        robot_id=meta.robot_id,
        model=meta.model,
        dof=n,
        joint_names=list(meta.joint_names),
    )
    for key in _META_ARRAYS:
        m[key] = f64_bytes(getattr(meta, key), (n,), f"meta.{key}")
    m.update(
        period_ns=meta.period_ns,
        gravity_compensated=bool(meta.gravity_compensated),
        model_hash=meta.model_hash,
        scene=meta.scene,
    )
    return pack(m)
