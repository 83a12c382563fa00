"""MCAP logs with JSON-encoded messages and JSON schemas (readable by Foxglove and `mcap`),
plus any extra channels a caller adds (the Foxglove schemas of :mod:`rabic_foxglove.recording`)."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from rabic_contract.robot import RobotMeta
from rabic_scenarios.runlog import SCENE_DECIMATION, RunLog

RunChannels = Callable[[Writer, RunLog, RobotMeta, str], int]
"""Extra channels of a run's log: ``(writer, log, robot meta, controller kind) -> messages
written`` (e.g. :func:`rabic_foxglove.recording.write_run_channels`)."""


def _array_schema(title: str, fields: dict[str, str]) -> bytes:
    props: dict[str, Any] = {}
    for name, kind in fields.items():
        if kind == "array":
            props[name] = {"type": "array", "items": {"type": "number"}}
        else:
            props[name] = {"type": kind}
    return json.dumps({"title": title, "type": "object", "properties": props}).encode()


STATE_FIELDS = {
    "tick": "integer",
    "time_s": "number",
    "q": "array",
    "dq": "array",
    "tau_cmd": "array",
    "tau_measured": "array",
    "tau_ext": "array",
    "contact_force_N": "number",
    "torque_limited": "boolean",
}
COMMAND_FIELDS = {"state_seq": "integer", "tau": "array"}
CONTROLLER_FIELDS = {
    "theta_d": "array",
    "theta_r": "array",
    "e_ref": "array",
    "xi1": "array",
    "xi2": "array",
    "z": "array",
    "phi_hat": "array",
    "psi_hat": "array",
}
SCENE_FIELDS = {
    "box_pos_m": "array",
    "box_tilt_deg": "number",
    "box_displacement_m": "number",
    "box_on_support": "boolean",
    "contact_force_N": "number",
}


class JsonMcapWriter:
    """A thin MCAP writer for JSON channels. Use as a context manager or call :meth:`close`."""

    def __init__(self, path: str | Path | IO[bytes], *, chunk_size: int = 1 << 20) -> None:
        self._own = not hasattr(path, "write")
        self._fh: IO[bytes] = open(path, "wb") if self._own else path  # type: ignore[arg-type,assignment]  # noqa: SIM115
        self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="rabic-hil")
        self._channels: dict[str, int] = {}
        self.count = 0

    def channel(self, topic: str, schema_name: str, schema: bytes) -> int:
        """Register (once) a JSON channel and return its id."""
        if topic not in self._channels:
            sid = self._writer.register_schema(name=schema_name, encoding="jsonschema", data=schema)
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        return self._channels[topic]

    @property
    def writer(self) -> Writer:
        """The underlying MCAP writer (for channels of other encodings)."""
        return self._writer

    def write(
        self, channel_id: int, msg: dict[str, Any], log_time_ns: int, publish_time_ns: int, seq: int
    ) -> None:
        """Append one message."""
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            publish_time=publish_time_ns,
            data=json.dumps(msg, separators=(",", ":")).encode(),
            sequence=seq & 0xFFFFFFFF,
        )
        self.count += 1

    def close(self) -> None:
        """Write the summary and close the file."""
        self._writer.finish()
        if self._own:
            self._fh.close()

    def __enter__(self) -> JsonMcapWriter:
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _l(row: Any) -> list[float]:
    return [float(v) for v in row.ravel()]


def write_run_mcap(
    log: RunLog,
    path: Path,
    meta: RobotMeta | None = None,
    controller: str = "",
    extra: Sequence[RunChannels] = (),
) -> int:
    """Every step of a run: /state, /command, /controller (and /scene every 10 steps), then
    the ``extra`` channels (given the robot's ``meta`` and the ``controller`` kind).

    Times are simulated time in ns since the start of the run. Returns the message count.
    """
    with JsonMcapWriter(path) as w:
        c_state = w.channel("/state", "rabic.State", _array_schema("rabic.State", STATE_FIELDS))
        c_cmd = w.channel("/command", "rabic.Command", _array_schema("rabic.Command", COMMAND_FIELDS))
        c_ctl = w.channel(
            "/controller", "rabic.Controller", _array_schema("rabic.Controller", CONTROLLER_FIELDS)
        )
        c_scene = w.channel("/scene", "rabic.Scene", _array_schema("rabic.Scene", SCENE_FIELDS))
        q, dq, tq, tm, te = (
            log.q.tolist(),
            log.dq.tolist(),
            log.tau_applied.tolist(),
            log.tau_measured.tolist(),
            log.tau_ext.tolist(),
        )
        tc, td, tr = log.tau_cmd.tolist(), log.theta_d.tolist(), log.theta_r.tolist()
        er = (log.theta_r - log.q).tolist()
        x1, x2, z, ps = log.xi1.tolist(), log.xi2.tolist(), log.z.tolist(), log.psi_hat.tolist()
        ph = log.phi_hat.reshape(log.steps, -1).tolist()
        cf, lim, ts = log.contact_force.tolist(), log.torque_limited.tolist(), log.t_s.tolist()
        for k in range(log.steps):
            t_ns = round(ts[k] * 1e9)
            w.write(
                c_state,
                {
                    "tick": k,
                    "time_s": ts[k],
                    "q": q[k],
                    "dq": dq[k],
                    "tau_cmd": tq[k],
                    "tau_measured": tm[k],
                    "tau_ext": te[k],
                    "contact_force_N": cf[k],
                    "torque_limited": lim[k],
                },
                t_ns,
                t_ns,
                k,
            )
            w.write(c_cmd, {"state_seq": k, "tau": tc[k]}, t_ns, t_ns, k)
            w.write(
                c_ctl,
                {
                    "theta_d": td[k],
                    "theta_r": tr[k],
                    "e_ref": er[k],
                    "xi1": x1[k],
                    "xi2": x2[k],
                    "z": z[k],
                    "phi_hat": ph[k],
                    "psi_hat": ps[k],
                },
                t_ns,
                t_ns,
                k,
            )
        for i, obs in enumerate(log.scene):
            k = i * SCENE_DECIMATION
            t_ns = round(k * (ts[1] - ts[0] if log.steps > 1 else 1e-3) * 1e9)
            msg = {
                key: (list(v) if isinstance(v, tuple | list) else v)
                for key, v in obs.items()
                if key in SCENE_FIELDS
            }
            w.write(c_scene, msg, t_ns, t_ns, i)
        extra_count = sum(add(w.writer, log, meta, controller) for add in extra) if meta is not None else 0
        return w.count + extra_count
