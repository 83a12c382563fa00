"""Reusable 1 kHz encoders with a fixed byte layout (re-exported by :mod:`rabic_contract.codec`).

The fixed parts of the msgpack map (keys, type tags, ids) are written once; each encode
overwrites only the values. Integers are laid out as uint64 (``0xcf``), floats as float64
(``0xcb``), bools as one byte, arrays as bin of fixed size: all ordinary msgpack, which
every decoder reads exactly like the generic encoders' minimal encoding.
"""

from __future__ import annotations

import struct
import time
from typing import Final

import msgpack
import numpy as np

from rabic_contract._fields import F64, STATE_ARRAYS, STATE_JOINT_ARRAYS, UINT64_MAX
from rabic_contract.errors import ParameterError
from rabic_contract.keys import validate_robot_id
from rabic_contract.messages import KIND_COMMAND, KIND_STATE, POSE_SIZE, SCHEMA_VERSION
from rabic_contract.robot import MODES, FloatArray, RobotState

_U64: Final = struct.Struct(">Q")
_F64BE: Final = struct.Struct(">d")


class _FixedLayout:
    """Builds a msgpack map whose values sit at fixed byte offsets.

    Integers are laid out as uint64 (``0xcf``), floats as float64 (``0xcb``), bools as one
    byte, arrays as bin of a fixed size: all valid msgpack, so any decoder reads it.
    """

    def __init__(self) -> None:
        self._body = bytearray()
        self._entries = 0
        self._offsets: dict[str, int] = {}

    def _key(self, key: str) -> None:
        self._body += _pack_any(key)
        self._entries += 1

    def const(self, key: str, value: object) -> None:
        self._key(key)
        self._body += _pack_any(value)

    def u64(self, key: str) -> None:
        self._key(key)
        self._body.append(0xCF)
        self._offsets[key] = len(self._body)
        self._body += bytes(8)

    def f64(self, key: str) -> None:
        self._key(key)
        self._body.append(0xCB)
        self._offsets[key] = len(self._body)
        self._body += bytes(8)

    def boolean(self, key: str) -> None:
        self._key(key)
        self._offsets[key] = len(self._body)
        self._body.append(0xC2)

    def f64_array(self, key: str, n: int) -> None:
        self._key(key)
        self._body += _pack_any(bytes(8 * n))
        self._offsets[key] = len(self._body) - 8 * n

    def build(self, extra_entries: int = 0) -> tuple[bytearray, dict[str, int]]:
        """The buffer and each value's offset; ``extra_entries`` are appended by the caller."""
        n = self._entries + extra_entries
        header = bytes([0x80 | n]) if n <= 15 else b"\xde" + n.to_bytes(2, "big")
        return bytearray(header) + self._body, {k: v + len(header) for k, v in self._offsets.items()}


def _pack_any(value: object) -> bytes:
    out: bytes = msgpack.packb(value)
    return out


def _u64_error(names: str) -> ParameterError:
    return ParameterError(names, "a value is not an integer in range", f"[0, {UINT64_MAX}]")


class StateEncoder:
    """Reusable ``state`` encoder for one robot: fixed parts are prepared once.

    Each :meth:`encode` overwrites the values in a preallocated buffer and returns one
    new ``bytes``. Not thread-safe: one encoder per sending thread.
    """

    __slots__ = ("_arrays", "_buf", "_off", "_tails", "dof", "robot_id")

    def __init__(self, robot_id: str, dof: int) -> None:
        """Prepare the layout.

        Args:
            robot_id: the sending robot's id.
            dof: number of joints, >= 1.

        Raises:
            ParameterError: invalid robot id or dof.
        """
        validate_robot_id(robot_id)
        if dof < 1:
            raise ParameterError("dof", f"got {dof}", "an integer >= 1")
        self.robot_id = robot_id
        self.dof = dof
        lay = _FixedLayout()
        lay.const("v", SCHEMA_VERSION)
        lay.const("kind", KIND_STATE)
        lay.u64("seq")
        lay.u64("t_send_ns")
        lay.const("robot_id", robot_id)
        lay.u64("tick")
        lay.f64("time_s")
        for key in STATE_JOINT_ARRAYS:
            lay.f64_array(key, dof)
        lay.f64_array("pose_ee", POSE_SIZE)
        lay.f64("contact_force_N")
        lay.boolean("reflex")
        lay.boolean("torque_limited")
        lay.f64("success_rate")
        self._buf, self._off = lay.build(extra_entries=1)  # + "mode", a variable-length str
        self._arrays = tuple(
            np.frombuffer(
                self._buf,
                dtype=F64,
                count=POSE_SIZE if k == "pose_ee" else dof,
                offset=self._off[k],
            )
            for k in STATE_ARRAYS
        )
        self._tails = {mode: _pack_any("mode") + _pack_any(mode) for mode in MODES}

    def encode(self, state: RobotState, seq: int, t_send_ns: int | None = None) -> bytes:
        """Encode ``state`` as the message number ``seq``.

        Args:
            state: the state to send (``state.dof`` must match).
            seq: this message's sequence number, in [0, 2**64).
            t_send_ns: send time [ns]; default ``time.monotonic_ns()`` now.

        Raises:
            ParameterError: wrong dof or array shape, unknown mode, seq out of range.
        """
        tail = self._tails.get(state.mode)
        if tail is None:
            raise ParameterError("state.mode", f"got {state.mode!r}", f"one of {MODES}")
        buf = self._buf
        off = self._off
        n = self.dof
        for dst, src in zip(
            self._arrays,
            (
                state.q_rad,
                state.dq_rad_per_s,
                state.tau_cmd_Nm,
                state.tau_measured_Nm,
                state.tau_ext_Nm,
                state.pose_ee,
            ),
            strict=True,
        ):
            if src.shape != dst.shape:
                raise ParameterError("state", f"array of shape {src.shape}, dof {n}", f"shape {dst.shape}")
            dst[:] = src
        try:
            _U64.pack_into(buf, off["seq"], seq)
            _U64.pack_into(buf, off["t_send_ns"], time.monotonic_ns() if t_send_ns is None else t_send_ns)
            _U64.pack_into(buf, off["tick"], state.tick)
        except struct.error:
            raise _u64_error("seq/t_send_ns/tick") from None
        _F64BE.pack_into(buf, off["time_s"], state.time_s)
        _F64BE.pack_into(buf, off["contact_force_N"], state.contact_force_N)
        _F64BE.pack_into(buf, off["success_rate"], state.success_rate)
        buf[off["reflex"]] = 0xC3 if state.reflex else 0xC2
        buf[off["torque_limited"]] = 0xC3 if state.torque_limited else 0xC2
        return b"".join((buf, tail))


class CommandEncoder:
    """Reusable ``command`` encoder for one controller: fixed parts are prepared once.

    Not thread-safe: one encoder per sending thread.
    """

    __slots__ = ("_buf", "_o_seq", "_o_state_seq", "_o_t", "_tau", "controller_id", "dof")

    def __init__(self, controller_id: str, dof: int) -> None:
        """Prepare the layout.

        Args:
            controller_id: the sending controller's id (non-empty).
            dof: number of joints, >= 1.

        Raises:
            ParameterError: empty id or invalid dof.
        """
        if not controller_id:
            raise ParameterError("controller_id", "is empty", "a non-empty string")
        if dof < 1:
            raise ParameterError("dof", f"got {dof}", "an integer >= 1")
        self.controller_id = controller_id
        self.dof = dof
        lay = _FixedLayout()
        lay.const("v", SCHEMA_VERSION)
        lay.const("kind", KIND_COMMAND)
        lay.u64("seq")
        lay.u64("t_send_ns")
        lay.const("controller_id", controller_id)
        lay.u64("state_seq")
        lay.f64_array("tau_Nm", dof)
        self._buf, off = lay.build()
        self._o_seq = off["seq"]
        self._o_t = off["t_send_ns"]
        self._o_state_seq = off["state_seq"]
        self._tau = np.frombuffer(self._buf, dtype=F64, count=dof, offset=off["tau_Nm"])

    def encode(self, tau_Nm: FloatArray, state_seq: int, seq: int, t_send_ns: int | None = None) -> bytes:
        """Encode a command.

        Args:
            tau_Nm: desired torque without gravity [Nm], shape (dof,).
            state_seq: ``seq`` of the state answered.
            seq: this command's sequence number, in [0, 2**64).
            t_send_ns: send time [ns]; default ``time.monotonic_ns()`` now.

        Raises:
            ParameterError: wrong shape, or a number out of the uint64 range.
        """
        if tau_Nm.shape != self._tau.shape:
            raise ParameterError("tau_Nm", f"shape {tau_Nm.shape}", f"shape ({self.dof},)")
        self._tau[:] = tau_Nm
        buf = self._buf
        try:
            _U64.pack_into(buf, self._o_seq, seq)
            _U64.pack_into(buf, self._o_state_seq, state_seq)
            _U64.pack_into(buf, self._o_t, time.monotonic_ns() if t_send_ns is None else t_send_ns)
        except struct.error:
            raise _u64_error("seq/state_seq/t_send_ns") from None
        return bytes(buf)
