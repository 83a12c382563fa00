"""A minimal Foxglove WebSocket client for the tests: the ``websockets`` package for the
socket, ``protobuf`` to decode the SDK's messages from the schemas the server advertises.

Foxglove's protocol, as far as a subscriber needs it: the server sends ``serverInfo`` and
``advertise`` (JSON text frames; protobuf schemas are base64 ``FileDescriptorSet``s); the
client sends ``subscribe`` with its own subscription ids; message data arrives as binary
frames ``0x01 | u32 subscription id | u64 log time [ns] | payload`` (little endian).
"""

from __future__ import annotations

import base64
import json
import struct
import time
from dataclasses import dataclass
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
"""foxglove-sdk 0.30 speaks ``foxglove.sdk.v1`` (the successor of ``foxglove.websocket.v1``,
which older servers speak): offer both, the server picks."""
OP_MESSAGE_DATA = 0x01


@dataclass(frozen=True, slots=True)
class Received:
    """One message: its topic, log time [ns] and the decoded payload (protobuf message or dict)."""

    topic: str
    log_time_ns: int
    msg: Any


class FoxgloveClient:
    """A subscriber. Use as a context manager (the socket is closed on exit)."""

    def __init__(self, url: str, timeout_s: float = 10.0) -> None:
        self.ws: ClientConnection = connect(
            url,
            subprotocols=list(SUBPROTOCOLS),
            open_timeout=timeout_s,
            max_size=64 << 20,  # type: ignore[list-item]
        )
        self.channels: dict[int, dict[str, Any]] = {}
        self.server_info: dict[str, Any] = {}
        self._subs: dict[int, int] = {}  # subscription id -> channel id
        self._classes: dict[int, Any] = {}

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection."""
        self.ws.close()

    @property
    def subprotocol(self) -> str | None:
        """The subprotocol the server chose."""
        return self.ws.subprotocol

    def _handle_text(self, text: str) -> None:
        m = json.loads(text)
        if m["op"] == "serverInfo":
            self.server_info = m
        elif m["op"] == "advertise":
            for c in m["channels"]:
                self.channels[c["id"]] = c
        elif m["op"] == "unadvertise":
            for cid in m["channelIds"]:
                self.channels.pop(cid, None)

    def pump(self, timeout_s: float) -> list[Received]:
        """Read for ``timeout_s``; returns the messages received (control frames applied)."""
        out: list[Received] = []
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                break
            if isinstance(frame, str):
                self._handle_text(frame)
                continue
            if frame[0] != OP_MESSAGE_DATA:
                continue
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            cid = self._subs[sub_id]
            out.append(Received(self.channels[cid]["topic"], log_time, self._decode(cid, frame[13:])))
        return out

    def wait_channels(self, topics: set[str], timeout_s: float) -> dict[str, dict[str, Any]]:
        """Read until every topic in ``topics`` is advertised; returns topic → channel."""
        deadline = time.monotonic() + timeout_s
        while True:
            by_topic = {c["topic"]: c for c in self.channels.values()}
            if topics <= set(by_topic):
                return by_topic
            if time.monotonic() > deadline:
                raise AssertionError(f"not advertised within {timeout_s} s: {sorted(topics - set(by_topic))}")
            self.pump(0.2)

    def subscribe(self, topics: set[str]) -> None:
        """Subscribe to advertised topics (one subscription id per channel)."""
        subs = []
        for cid, c in self.channels.items():
            if c["topic"] in topics:
                sub_id = len(self._subs) + 1
                self._subs[sub_id] = cid
                subs.append({"id": sub_id, "channelId": cid})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _decode(self, cid: int, payload: bytes) -> Any:
        c = self.channels[cid]
        if c["encoding"] == "json":
            return json.loads(payload)
        if c["encoding"] != "protobuf":
            raise AssertionError(f"unexpected encoding {c['encoding']!r} on {c['topic']}")
        cls = self._classes.get(cid)
        if cls is None:
            cls = message_class(c["schemaName"], base64.b64decode(c["schema"]))
            self._classes[cid] = cls
        return cls.FromString(payload)


def message_class(schema_name: str, file_descriptor_set: bytes) -> Any:
    """The protobuf message class of ``schema_name`` from a serialized ``FileDescriptorSet``
    (what Foxglove advertises and MCAP stores for protobuf schemas)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
