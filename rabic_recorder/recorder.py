"""Record every message of one robot to an MCAP file, and read such a file back.

:func:`record` is `rabic record` (and the recorder of `rabic up --record`): it stops on
SIGINT/SIGTERM (the file is then complete) or after ``duration_s``; after a SIGKILL the
completed chunks (at most ``chunk_s`` old) stay readable.

**What is recorded.** Every payload received on ``rabic/{robot}/state``, ``command``,
``telemetry`` and ``health``, plus the robot's ``meta`` (queried whenever its liveliness
token appears). Each payload is written twice:

- on ``/rabic/{robot}/{kind}``, message encoding ``json`` with a ``jsonschema`` schema
  (``rabic.{kind}``): the wire map with every ``f64[n]`` bin as a JSON array of numbers
  (non-finite values, allowed only in ``meta`` limits, become ``null``), so Foxglove plots
  ``q_rad[0]`` or ``rtt_us.p99`` directly. Payloads the decoder rejects get no JSON
  message (they are counted by reason);
- on ``/raw/rabic/{robot}/{kind}``, message encoding ``msgpack``, no schema: the payload
  bytes exactly as received, rejected ones included. ``rabic replay`` re-publishes these;
- on whatever channels a :class:`RecordingTap` adds from the decoded messages (`rabic record`
  adds the Foxglove ones of :mod:`rabic_foxglove.recording`: the robot in 3D, typed streams).

Channel metadata ``key`` holds the Zenoh key. Times: ``log_time`` is the recorder's
``CLOCK_MONOTONIC`` when the sample arrived (taken in the subscriber callback),
``publish_time`` the sender's ``t_send_ns`` (its ``CLOCK_MONOTONIC``; on one machine the
two are comparable: ``log_time − publish_time`` is the transport latency), ``sequence``
the message's ``seq`` (low 32 bits; the JSON keeps it whole). A ``rabic.clock`` metadata
record gives the wall-clock time at the start.

**Nothing lost.** Subscriber callbacks only append ``(kind, payload, receive time)`` to a
queue; one writer thread decodes, converts and writes. Per sender and key the writer
checks that ``seq`` grows by one and counts gaps. A chunk is closed and flushed to the OS
at least every ``chunk_s`` (default 1 s): after a SIGKILL every completed chunk is
readable with :func:`read_recording`; SIGINT/SIGTERM finish the file with its summary.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import json
import logging
import os
import queue
import struct
import sys
import threading
import time
from array import array
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

import msgpack
import msgspec
import numpy as np
import zenoh
from mcap.exceptions import InvalidMagic
from mcap.records import Channel, ChunkIndex, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from rabic_contract import codec
from rabic_contract.errors import DecodeError, ParameterError, RabicError
from rabic_contract.keys import RobotKeys, validate_robot_id
from rabic_contract.proc import run_until_signal
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.zenoh_config import ZenohOptions, open_session

log = logging.getLogger("rabic.record")

STREAMS = ("state", "command", "telemetry", "health")
"""The keys subscribed to, in ``rabic/{robot}/…``."""
KINDS = (*STREAMS, "meta")
"""Everything recorded (``meta`` comes from queries)."""
RAW_ENCODING = "msgpack"
RAW_PREFIX = "/raw"

_N = {"type": "number"}
_I = {"type": "integer"}
_S = {"type": "string"}
_B = {"type": "boolean"}
_A = {"type": "array", "items": {"type": ["number", "null"]}}
_LAT = {"type": "object", "properties": {k: _N for k in ("count", "p50", "p90", "p99", "p999", "max")}}
_HEADER = {"v": _I, "kind": _S, "seq": _I, "t_send_ns": _I}
_FIELDS: dict[str, dict[str, Any]] = {
    "state": {
        "robot_id": _S,
        "tick": _I,
        "time_s": _N,
        **{k: _A for k in ("q_rad", "dq_rad_per_s", "tau_cmd_Nm", "tau_measured_Nm", "tau_ext_Nm")},
        "pose_ee": _A,
        "contact_force_N": _N,
        "mode": _S,
        "reflex": _B,
        "torque_limited": _B,
        "success_rate": _N,
    },
    "command": {"controller_id": _S, "state_seq": _I, "tau_Nm": _A},
    "telemetry": {
        "controller_id": _S,
        "controller": _S,
        "params": _S,
        "tick": _I,
        "time_s": _N,
        "n_terms": _I,
        **{
            k: _A
            for k in (
                "theta_d_rad",
                "e_rad",
                "tau_Nm",
                "theta_r_rad",
                "xi1",
                "xi2",
                "z",
                "phi_hat",
                "psi_hat",
            )
        },
    },
    "health": {
        "robot_id": _S,
        **{k: _I for k in ("tick", "cycles", "misses", "stale", "consecutive_misses")},
        "consecutive_misses_max": _I,
        "rejected": {"type": "object", "additionalProperties": _I},
        "success_rate": _N,
        "success_rate_min": _N,
        "success_rate_min_recent": _N,
        "consecutive_misses_max_recent": _I,
        "rtt_us": _LAT,
        "jitter_us": _LAT,
        "reflex": _B,
        "reflex_reason": _S,
        "mode": _S,
        "lease_holder": _S,
    },
    "meta": {
        "robot_id": _S,
        "model": _S,
        "dof": _I,
        "joint_names": {"type": "array", "items": _S},
        **{
            k: _A
            for k in ("tau_max_Nm", "tau_rate_max_Nm_per_s", "q_min_rad", "q_max_rad", "dq_max_rad_per_s")
        },
        "period_ns": _I,
        "gravity_compensated": _B,
        "model_hash": _S,
        "scene": _S,
    },
}


def json_schema(kind: str) -> bytes:
    """The JSON schema of the JSON channel of ``kind``."""
    props = {**_HEADER, **_FIELDS[kind]}
    return json.dumps({"title": f"rabic.{kind}", "type": "object", "properties": props}).encode()


_MSGPACK = msgspec.msgpack.Decoder()
_JSON = msgspec.json.Encoder()  # NaN and ±inf become null; floats in their shortest round-trip form
_NATIVE_F64 = sys.byteorder == "little"


def _jsonable(value: Any) -> Any:
    if isinstance(value, bytes):  # f64[n], little-endian
        if _NATIVE_F64 and len(value) % 8 == 0:
            return memoryview(value).cast("d").tolist()
        return np.frombuffer(value, dtype="<f8").tolist()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    return value


def payload_to_json(payload: bytes) -> dict[str, Any]:
    """The wire map of an accepted payload as JSON-ready values (bins → number arrays)."""
    out: dict[str, Any] = _jsonable(_MSGPACK.decode(payload))
    return out


def payload_json_bytes(payload: bytes) -> bytes:
    """The JSON text of an accepted payload (non-finite numbers as ``null``).

    msgspec's encoder, not :func:`json.dumps`: the recorder writes one of these per state
    and per command (2 kHz), and on this kind of 2-core machine json's float formatting
    alone took ~25 µs of a state, msgspec ~2 µs (the recorder used ~46 % of a CPU, half
    of it in JSON).
    """
    return _JSON.encode(payload_to_json(payload))


# ---------------------------------------------------------------- extra channels


class RecordingTap(Protocol):
    """Extra channels written from the decoded messages into the same file (on the writer
    thread, in arrival order)."""

    def write(self, kind: str, msg: Any, log_ns: int) -> None:
        """One accepted message of ``kind`` (its decoded ``*Msg``) received at ``log_ns``."""
        ...


TapFactory = Callable[[Writer, str], RecordingTap]
"""Makes a tap for ``(the file's MCAP writer, robot id)``; it registers its channels there."""


# ---------------------------------------------------------------- decoding per kind


@dataclass
class _Decoded:
    seq: int
    t_send_ns: int
    sender: str


def _command_dof(payload: bytes) -> int:
    """dof of a command before any state was seen: from its ``tau_Nm`` length."""
    try:
        tau = msgpack.unpackb(payload).get("tau_Nm")
    except Exception:
        return 1
    return max(1, len(tau) // 8) if isinstance(tau, bytes) else 1


def _decode(kind: str, payload: bytes, dof: int | None) -> tuple[_Decoded, int | None, Any]:
    """Validate ``payload`` with the decoder of its key; returns (header, dof learnt, the
    decoded message).

    Raises:
        DecodeError: the payload does not match the contract.
    """
    if kind == "state":
        s = codec.decode_state(payload, dof)
        return _Decoded(s.seq, s.t_send_ns, s.robot_id), s.dof, s
    if kind == "command":
        c = codec.decode_command(payload, dof or _command_dof(payload))
        return _Decoded(c.seq, c.t_send_ns, c.controller_id), dof, c
    if kind == "telemetry":
        t = codec.decode_telemetry(payload, dof)
        return _Decoded(t.seq, t.t_send_ns, t.controller_id), t.dof, t
    if kind == "health":
        h = codec.decode_health(payload)
        return _Decoded(h.seq, h.t_send_ns, h.robot_id), dof, h
    m = codec.decode_meta(payload)
    return _Decoded(m.seq, m.t_send_ns, m.meta.robot_id), m.meta.dof, m


# ---------------------------------------------------------------- the MCAP file


class PackedChunkIndexes:
    """The MCAP writer's chunk indexes, each kept packed in one ``bytes`` until the summary
    is written, instead of a :class:`ChunkIndex` with a dict of per-channel offsets.

    The writer must hold one index per chunk until the end (the file's summary lists them).
    With this file's ~24 channels a :class:`ChunkIndex` takes ~2.3 kB of Python objects, and
    the recorder closes a chunk every second: 1 800 of them, ~4 MB, were most of the
    recorder's 5.4 MB RSS growth in a 30-minute soak (2026-12-24 l). Packed: ~0.3 kB each.
    Iterating yields equal :class:`ChunkIndex` objects in order, so the file is byte for
    byte what mcap's own list gives (a test compares the two).
    """

    _HEAD = struct.Struct("<7QH")

    def __init__(self) -> None:
        self._packed: list[bytes] = []

    def append(self, index: ChunkIndex) -> None:
        """Keep ``index`` (what the writer does at each chunk it closes)."""
        comp = index.compression.encode()
        offsets = index.message_index_offsets
        self._packed.append(
            self._HEAD.pack(
                index.message_start_time,
                index.message_end_time,
                index.chunk_start_offset,
                index.chunk_length,
                index.message_index_length,
                index.compressed_size,
                index.uncompressed_size,
                len(offsets),
            )
            + bytes([len(comp)])
            + comp
            + array("H", offsets.keys()).tobytes()
            + array("Q", offsets.values()).tobytes()
        )

    def __len__(self) -> int:
        return len(self._packed)

    def __iter__(self) -> Iterator[ChunkIndex]:
        head = self._HEAD
        for p in self._packed:
            start, end, offset, length, mi_length, c_size, u_size, n = head.unpack_from(p)
            k = head.size
            comp = p[k + 1 : k + 1 + p[k]].decode()
            k += 1 + p[k]
            ids, offs = array("H"), array("Q")
            ids.frombytes(p[k : k + 2 * n])
            offs.frombytes(p[k + 2 * n : k + 10 * n])
            yield ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=offset,
                chunk_length=length,
                message_index_offsets=dict(zip(ids, offs, strict=True)),
                message_index_length=mi_length,
                compression=comp,
                compressed_size=c_size,
                uncompressed_size=u_size,
            )


def pack_chunk_indexes(writer: Writer) -> bool:
    """Give a new ``writer`` a :class:`PackedChunkIndexes` for its chunk indexes; returns
    whether it could (mcap 1.6 keeps them in a private list: a version that does not is
    left as it is, with the memory it costs; a test notices)."""
    name = "_Writer__chunk_indices"
    current = getattr(writer, name, None)
    if not isinstance(current, list) or current:
        return False
    setattr(writer, name, PackedChunkIndexes())
    return True


class RecordingWriter:
    """The MCAP file: a JSON and a raw channel per kind, and the taps' channels; chunks
    closed on time.

    Not thread-safe: one writer thread.
    """

    def __init__(
        self,
        out: IO[bytes],
        robot_id: str,
        chunk_s: float,
        chunk_size: int,
        taps: Sequence[TapFactory] = (),
    ) -> None:
        self._fh = out
        self._w = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        pack_chunk_indexes(self._w)  # ~0.3 kB per chunk held until the summary, not ~2.3 kB
        self._w.start(profile="", library="rabic-hil record")
        self._w.add_metadata(
            "rabic.clock",
            {
                "log_time": "recorder CLOCK_MONOTONIC at arrival [ns]",
                "publish_time": "sender t_send_ns (its CLOCK_MONOTONIC) [ns]",
                "monotonic_at_start_ns": str(time.monotonic_ns()),
                "wall_clock_at_start": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            },
        )
        self._json: dict[str, int] = {}
        self._raw: dict[str, int] = {}
        keys = RobotKeys.for_robot(robot_id)
        for kind in KINDS:
            key = getattr(keys, kind)
            sid = self._w.register_schema(name=f"rabic.{kind}", encoding="jsonschema", data=json_schema(kind))
            self._json[kind] = self._w.register_channel(
                topic=f"/{key}", message_encoding="json", schema_id=sid, metadata={"key": key}
            )
            self._raw[kind] = self._w.register_channel(
                topic=f"{RAW_PREFIX}/{key}", message_encoding=RAW_ENCODING, schema_id=0, metadata={"key": key}
            )
        self._chunk_ns = int(chunk_s * 1e9)
        self._last_flush = time.monotonic_ns()
        self._taps = [make(self._w, robot_id) for make in taps]
        self._rlog = RateLimitedLog(log, period_s=10.0)

    def write(self, kind: str, payload: bytes, log_ns: int, header: _Decoded | None, msg: Any = None) -> None:
        """Write one payload (raw always; JSON when it was accepted: ``header`` given; the
        taps' channels from the decoded ``msg``)."""
        seq = header.seq if header is not None else 0
        pub = header.t_send_ns if header is not None else log_ns
        self._w.add_message(
            channel_id=self._raw[kind],
            log_time=log_ns,
            publish_time=pub,
            data=payload,
            sequence=seq & 0xFFFFFFFF,
        )
        if header is not None:
            data = payload_json_bytes(payload)
            self._w.add_message(
                channel_id=self._json[kind],
                log_time=log_ns,
                publish_time=pub,
                data=data,
                sequence=seq & 0xFFFFFFFF,
            )
        if msg is not None:
            for tap in self._taps:
                try:
                    tap.write(kind, msg, log_ns)
                except Exception as exc:  # a tap must not cost the recording
                    self._rlog.warning(f"tap:{kind}", "extra channels of %s failed: %r", kind, exc)

    def maybe_flush(self, now_ns: int) -> None:
        """Close the chunk in progress and push it to the OS if ``chunk_s`` has passed."""
        if now_ns - self._last_flush >= self._chunk_ns:
            self._w.flush()
            self._last_flush = now_ns

    def finish(self, summary: dict[str, str]) -> None:
        """Write the summary metadata, the index and the footer."""
        self._w.add_metadata("rabic.recording", summary)
        self._w.finish()
        self._fh.flush()


# ---------------------------------------------------------------- the recorder


@dataclass
class RecordStats:
    """What the recorder saw.

    Attributes:
        received: payloads per kind (all, rejected included).
        rejected: payloads per kind that the decoder rejected, by reason.
        gaps: messages missing per kind (``seq`` jumps by more than one, per sender).
        restarts: a sender's ``seq`` went back (a restarted process) per kind.
        last_seq: the last ``seq`` per (kind, sender).
    """

    received: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))
    rejected: dict[str, dict[str, int]] = field(default_factory=dict)
    gaps: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))
    restarts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))
    last_seq: dict[tuple[str, str], int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        """All payloads received."""
        return sum(self.received.values())

    def summary(self) -> dict[str, str]:
        """As MCAP metadata (str → str)."""
        return {
            "received": json.dumps(self.received),
            "rejected": json.dumps(self.rejected),
            "gaps": json.dumps(self.gaps),
            "restarts": json.dumps(self.restarts),
        }


class Recorder:
    """Subscribes to one robot's keys and writes everything to an MCAP file."""

    def __init__(
        self,
        session: zenoh.Session,
        robot_id: str,
        out: IO[bytes],
        *,
        chunk_s: float = 1.0,
        chunk_size: int = 16 << 20,
        taps: Sequence[TapFactory] = (),
    ) -> None:
        """Prepare the file; nothing is subscribed before :meth:`run`.

        Args:
            session: an open Zenoh session (the caller closes it).
            robot_id: the robot to record.
            out: the file, opened for binary writing.
            chunk_s: close a chunk at least this often [s] (what a SIGKILL may lose).
            chunk_size: or when it holds this many bytes (uncompressed).
            taps: extra channels from the decoded messages (e.g. the Foxglove ones).
        """
        self.session = session
        self.keys = RobotKeys.for_robot(robot_id)
        self.stats = RecordStats()
        self._file = RecordingWriter(out, robot_id, chunk_s, chunk_size, taps)
        self._queue: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()
        self._meta_wanted = threading.Event()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._dof: int | None = None
        self._rlog = RateLimitedLog(log)

    def _callback(self, kind: str) -> Callable[[zenoh.Sample], None]:
        put = self._queue.put

        def on_sample(sample: zenoh.Sample) -> None:
            t_rx = time.monotonic_ns()
            put((kind, sample.payload.to_bytes(), t_rx))

        return on_sample

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._meta_wanted.set()  # a robot (re)appeared: record its meta

    def _meta_loop(self) -> None:
        while not self._stop.is_set():
            if not self._meta_wanted.wait(0.2):
                continue
            self._meta_wanted.clear()
            try:
                for reply in self.session.get(self.keys.meta, timeout=2.0):
                    if reply.ok is not None:
                        self._queue.put(("meta", reply.ok.payload.to_bytes(), time.monotonic_ns()))
            except zenoh.ZError as exc:
                log.warning("meta query failed: %s", exc)

    def wait_ready(self, timeout_s: float) -> bool:
        """Whether the subscribers are declared (within ``timeout_s``)."""
        return self._ready.wait(timeout_s)

    def stop(self) -> None:
        """End :meth:`run` (from another thread or a signal handler)."""
        self._stop.set()

    def _handle(self, kind: str, payload: bytes, t_rx: int) -> None:
        st = self.stats
        st.received[kind] += 1
        try:
            header, dof, msg = _decode(kind, payload, self._dof if kind != "meta" else None)
        except DecodeError as exc:
            by_reason = st.rejected.setdefault(kind, {})
            by_reason[exc.reason] = by_reason.get(exc.reason, 0) + 1
            self._rlog.warning(
                f"{kind}:{exc.reason}", "recorded an invalid %s payload (raw only): %s", kind, exc
            )
            self._file.write(kind, payload, t_rx, None)
            return
        if kind in ("state", "meta"):
            self._dof = dof
        if kind != "meta":
            key = (kind, header.sender)
            last = st.last_seq.get(key)
            if last is not None:
                if header.seq > last + 1:
                    st.gaps[kind] += header.seq - last - 1
                    self._rlog.warning(
                        f"gap:{kind}",
                        "%s from %r: seq jumped from %d to %d (%d missing)",
                        kind,
                        header.sender,
                        last,
                        header.seq,
                        header.seq - last - 1,
                    )
                elif header.seq <= last:
                    st.restarts[kind] += 1
                    log.info(
                        "%s from %r: seq went back from %d to %d (restarted)",
                        kind,
                        header.sender,
                        last,
                        header.seq,
                    )
            st.last_seq[key] = header.seq
        self._file.write(kind, payload, t_rx, header, msg)

    def run(self) -> RecordStats:
        """Record until :meth:`stop`; then write everything still queued and finish."""
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(5e-4)  # callbacks must not wait long for the interpreter lock
        s = self.session
        subs = [s.declare_subscriber(getattr(self.keys, k), self._callback(k)) for k in STREAMS]
        alive = s.liveliness().declare_subscriber(self.keys.alive, self._on_alive, history=True)
        meta_thread = threading.Thread(target=self._meta_loop, name="record-meta", daemon=True)
        meta_thread.start()
        self._meta_wanted.set()
        self._ready.set()
        get = self._queue.get
        try:
            while not self._stop.is_set():
                try:
                    item = get(timeout=0.05)
                except queue.Empty:
                    self._file.maybe_flush(time.monotonic_ns())
                    continue
                self._handle(*item)
                self._file.maybe_flush(item[2])
        finally:
            for sub in subs:
                sub.undeclare()
            alive.undeclare()
            meta_thread.join(timeout=3.0)
            while True:
                try:
                    self._handle(*self._queue.get_nowait())
                except queue.Empty:
                    break
            self._file.finish(self.stats.summary())
            sys.setswitchinterval(old_switch)
        return self.stats


# ---------------------------------------------------------------- reading


class RecordingError(RabicError, ValueError):
    """A file is not a readable rabic recording."""


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One message of a recording.

    Attributes:
        key: the Zenoh key it was received on.
        kind: ``state``, ``command``, ``telemetry``, ``health`` or ``meta``.
        raw: from the raw channel (payload bytes) rather than the JSON one.
        log_time_ns: recorder's clock at arrival [ns].
        publish_time_ns: sender's ``t_send_ns`` [ns] (the arrival time for rejected payloads).
        sequence: ``seq`` (low 32 bits).
        data: the payload (raw) or the JSON text.
    """

    key: str
    kind: str
    raw: bool
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass
class ReadResult:
    """Whether :func:`read_recording` reached the file's footer.

    Attributes:
        complete: the file ends with its summary and footer (closed cleanly).
        error: why reading stopped early (a truncated file), ``""`` if complete.
    """

    complete: bool = False
    error: str = ""


def read_recording(
    path: str | Path, result: ReadResult | None = None, *, raw: bool | None = None
) -> Iterator[RecordedMessage]:
    """The messages of a recording's rabic channels (JSON and raw, those with a ``key``) in
    file order; a truncated file (SIGKILL) yields every completed chunk, then stops
    (``result.error`` says where).

    Args:
        path: the MCAP file.
        result: filled in with whether the file was complete.
        raw: only raw (True) or only JSON (False) messages; None: both.

    Raises:
        RecordingError: the file is not an MCAP file.
    """
    res = result if result is not None else ReadResult()
    channels: dict[int, tuple[str, str, bool]] = {}
    with open(path, "rb") as fh:
        reader = StreamReader(fh, validate_crcs=True)
        records = reader.records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                res.complete = True
                return
            except InvalidMagic as exc:
                raise RecordingError(f"{path} is not an MCAP file: {exc}") from None
            except Exception as exc:  # the end of a truncated file: partial record or chunk
                res.error = f"truncated: {exc!r}"
                return
            if isinstance(rec, Channel):
                key = rec.metadata.get("key")
                if key is None:  # not one of the rabic channels (the Foxglove ones): skipped
                    continue
                channels[rec.id] = (key, key.rsplit("/", 1)[-1], rec.message_encoding == RAW_ENCODING)
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or (raw is not None and ch[2] != raw):
                    continue
                yield RecordedMessage(
                    ch[0], ch[1], ch[2], rec.log_time, rec.publish_time, rec.sequence, rec.data
                )


# ---------------------------------------------------------------- the service


@dataclass(frozen=True, slots=True)
class RecordConfig:
    """What `rabic record` was asked to do.

    Attributes:
        robot_id: the robot whose keys are recorded.
        out: the MCAP file to write (replaced if it exists).
        duration_s: stop after this long [s]; None: until SIGINT/SIGTERM.
        chunk_s: close and flush a chunk at least this often [s].
        zenoh: how to open the session.
        taps: extra channels from the decoded messages (the CLI adds the Foxglove ones).
        raise_priority: run at :data:`RECORDER_NICE` (`rabic record` does, unless told
            ``--normal-priority``).
    """

    robot_id: str
    out: Path
    duration_s: float | None = None
    chunk_s: float = 1.0
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    taps: tuple[TapFactory, ...] = ()
    raise_priority: bool = False

    def __post_init__(self) -> None:
        validate_robot_id(self.robot_id)
        if self.duration_s is not None and not self.duration_s > 0:
            raise ParameterError("duration", f"got {self.duration_s}", "a time > 0 [s]")
        if not 0.01 <= self.chunk_s <= 60.0:
            raise ParameterError("chunk-seconds", f"got {self.chunk_s}", "0.01 to 60 [s]")


RECORDER_NICE = -10
"""The recorder's nice value (and its autogroup's, when it leads its own session): above
every ordinary process, below the real-time loops. At nice 0 a browser on the dashboard
took the CPU it needed (in a soak it wrote ~52 000 of the 60 000 states a minute, its queue
growing 11-21 MB a minute); at SCHED_FIFO it pushed a CPU past the kernel's real-time budget
(``sched_rt_runtime_us``: 95 % of each second) together with a loop process pinned there,
and the kernel then stopped every real-time thread on that CPU for the rest of the second
(50 ms without states, a reflex). It needs ~45-70 % of a core for 2 000 messages a second."""


def raise_priority(nice: int = RECORDER_NICE) -> bool:
    """This process at ``nice`` (threads started afterwards inherit it) and, if it leads
    its own session, its autogroup too (the fair scheduler shares the CPU between sessions
    first). Where not permitted (no CAP_SYS_NICE) one warning; returns whether it applied."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError as exc:
        log.warning(
            "recorder: cannot raise its priority to nice %d (%s): a busy machine can make it fall behind",
            nice,
            exc,
        )
        return False
    if os.getsid(0) == os.getpid():
        with contextlib.suppress(OSError):
            Path("/proc/self/autogroup").write_text(str(nice))
    return True


MMAP_THRESHOLD_BYTES = 1 << 20
"""Blocks of this size or more are mapped on their own and unmapped when freed (see
:func:`return_large_blocks`)."""
M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter


def return_large_blocks(threshold: int = MMAP_THRESHOLD_BYTES) -> bool:
    """Make glibc give large freed blocks back to the system at once: a fixed
    ``M_MMAP_THRESHOLD``. Returns whether the C library took it (glibc does; elsewhere
    nothing changes).

    Why the recorder needs it: every chunk (``chunk_s``, 1 s) builds and compresses a few MB
    of records and frees them. glibc maps such a block on its own, but after freeing one it
    raises its threshold above that size (up to 32 MiB) and serves the next ones from a
    thread's heap. There, smaller blocks allocated meanwhile sit above the freed chunk and keep
    its pages: the recorder's RSS grew in steps of 2-5 MB, up and down, by 6-9 MB over a
    30-minute soak. With the threshold fixed (which also stops glibc moving it), two
    recorders of the same loop side by side (`rabic record`, 8 minutes): +3.0 MB after the
    first minute against +4.8 MB, and 8 MB less in all."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    mallopt = getattr(libc, "mallopt", None)
    return bool(mallopt is not None and mallopt(M_MMAP_THRESHOLD, threshold) == 1)


WRITE_PIECE_BYTES = 64 << 10
"""The most one ``write()`` system call of the recorder copies into the page cache [bytes].

On a kernel that does not preempt (``preempt=none`` or ``voluntary``, as on this project's
VM: :func:`rabic_contract.rt.kernel_preemption`) a real-time loop thread woken on the CPU
where that copy runs waits until it ends, whatever the recorder's priority. A 1 s chunk is
~1 MB in one call; a real-time thread on the writer's CPU then woke up to 0.34–0.41 ms late
(p99 263–309 µs), against 0.18–0.22 ms (p99 118–140 µs) with 64 KiB calls and p99 43–72 µs
with no writer (`rabic bench wakeup`'s waker beside a writer of 8 MiB files in calls of
each size, 10 s each, 2026-12-25 05:54)."""


class _PieceFile(io.RawIOBase):
    """A file opened for writing whose every ``write`` copies at most
    :data:`WRITE_PIECE_BYTES` (the buffered writer around it loops over the pieces)."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self._fd

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        return os.lseek(self._fd, offset, whence)

    def write(self, data: Any) -> int:
        return os.write(self._fd, memoryview(data).cast("B")[:WRITE_PIECE_BYTES])

    def close(self) -> None:
        if not self.closed:
            os.close(self._fd)
        super().close()


def open_for_recording(path: Path) -> io.BufferedWriter:
    """``path`` opened (truncated) for writing in pieces of :data:`WRITE_PIECE_BYTES`."""
    return io.BufferedWriter(_PieceFile(path), buffer_size=WRITE_PIECE_BYTES)


def record(cfg: RecordConfig) -> int:
    """Record until a signal or ``duration_s``; returns the exit code."""
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    return_large_blocks()  # before the session: Zenoh's threads allocate too
    if cfg.raise_priority:
        raise_priority()  # before the session: Zenoh's threads inherit it
    with open_session(cfg.zenoh) as session, open_for_recording(cfg.out) as fh:
        rec = Recorder(session, cfg.robot_id, fh, chunk_s=cfg.chunk_s, taps=cfg.taps)
        timer = None
        if cfg.duration_s is not None:
            timer = threading.Timer(cfg.duration_s, rec.stop)
            timer.daemon = True
            timer.start()

        def announce() -> None:
            if rec.wait_ready(10.0):
                log.info("recording robot %r to %s (Ctrl-C stops)", cfg.robot_id, cfg.out)

        threading.Thread(target=announce, daemon=True).start()
        try:
            stats = run_until_signal(rec.run, rec.stop, name="record")
        finally:
            if timer is not None:
                timer.cancel()
    counts = ", ".join(f"{k} {n}" for k, n in stats.received.items())
    rejected = sum(sum(r.values()) for r in stats.rejected.values())
    log.info(
        "recorded %d messages to %s: %s; %d rejected by the decoders (kept raw); "
        "seq gaps %d; sender restarts %d",
        stats.total,
        cfg.out,
        counts,
        rejected,
        sum(stats.gaps.values()),
        sum(stats.restarts.values()),
    )
    return 0
