"""Re-publish a `rabic record` recording at its pace (or faster): `rabic replay FILE`.

The raw channels of the recording (the payload bytes as received) are put again on their
keys, paced by the recorder's arrival times (``log_time``: one clock for every sender, so
the pace is right also for a recording made across machines; it differs from the
senders' ``t_send_ns`` only by the transport latency), divided by ``--speed``
(``--speed inf``: as fast as possible).

``--robot NEWID`` re-publishes under another robot id: ``state``, ``health`` and ``meta``
carry the robot id, so they are decoded and re-encoded with the new one (same ``seq`` and
``t_send_ns``; a payload the decoder rejects cannot be re-encoded and is skipped, counted);
``command`` and ``telemetry`` bytes do not name the robot and go out unchanged. Without
``--robot`` every payload goes out byte for byte. Every recorded message goes out: the puts
wait for room on a congested link (the pace slips) instead of dropping as the live loop does.

So that the dashboard can show it, the replay declares the robot's liveliness token and
serves the first recorded ``meta`` on ``rabic/{robot}/meta``; with the default zenoh
options it listens on the hub, as a robot does, when the hub is free (no robot running),
and joins it otherwise. It refuses to replay onto the keys of a robot that is alive on the
network (the recorded commands would reach a live robot).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from rabic_contract import codec
from rabic_contract.clock import wait_until
from rabic_contract.errors import DecodeError, ParameterError, RabicError
from rabic_contract.keys import RobotKeys, robot_id_from_key, validate_robot_id
from rabic_contract.messages import MetaMsg, StateMsg
from rabic_contract.proc import run_until_signal
from rabic_contract.zenoh_config import (
    SessionOpenError,
    ZenohOptions,
    open_session,
    publisher_matched,
)
from rabic_recorder.recorder import ReadResult, read_recording

log = logging.getLogger("rabic.replay")

KINDS = ("state", "command", "telemetry", "health", "meta")


class ReplayRefused(RabicError, PermissionError):
    """The replay would publish onto the keys of a live robot."""


@dataclass(frozen=True, slots=True)
class ReplayConfig:
    """What `rabic replay` was asked to do.

    Attributes:
        path: the recording (a `rabic record` MCAP file; a truncated one is fine).
        robot_id: publish under this robot id (None: the recorded one).
        speed: pace factor (2: twice as fast; ``inf``: no pacing).
        kinds: the kinds re-published.
        wait_s: first wait up to this long for a subscriber to the robot's keys [s].
        zenoh: how to open the session.
    """

    path: Path
    robot_id: str | None = None
    speed: float = 1.0
    kinds: tuple[str, ...] = KINDS
    wait_s: float = 10.0
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)

    def __post_init__(self) -> None:
        if self.robot_id is not None:
            validate_robot_id(self.robot_id)
        if not self.wait_s >= 0:
            raise ParameterError("wait", f"got {self.wait_s}", "a time >= 0 [s]")
        if not self.speed > 0:
            raise ParameterError("speed", f"got {self.speed}", "a factor > 0, or inf (as fast as possible)")
        unknown = set(self.kinds) - set(KINDS)
        if unknown or not self.kinds:
            raise ParameterError("only", f"got {sorted(self.kinds)}", f"a comma-separated subset of {KINDS}")


@dataclass
class ReplayStats:
    """What was re-published.

    Attributes:
        sent: messages put, per kind.
        skipped: payloads that could not be re-encoded under the new id, per kind.
        wall_s: time the replay took [s].
        span_s: time the recording spans (arrival times) [s].
    """

    sent: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))
    skipped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(KINDS, 0))
    wall_s: float = 0.0
    span_s: float = 0.0


def rename(kind: str, payload: bytes, robot_id: str) -> bytes:
    """``payload`` with its robot id replaced (``state``, ``health``, ``meta``).

    Raises:
        DecodeError: the payload does not match the contract.
    """
    if kind == "state":
        s = codec.decode_state(payload)
        return codec.encode_state(
            StateMsg(robot_id=robot_id, seq=s.seq, t_send_ns=s.t_send_ns, state=s.state)
        )
    if kind == "health":
        h = codec.decode_health(payload)
        return codec.encode_health(dataclasses.replace(h, robot_id=robot_id))
    if kind == "meta":
        m = codec.decode_meta(payload)
        meta = dataclasses.replace(m.meta, robot_id=robot_id)
        return codec.encode_meta(MetaMsg(seq=m.seq, t_send_ns=m.t_send_ns, meta=meta))
    return payload


def _renamed_or_none(kind: str, payload: bytes, robot_id: str) -> bytes | None:
    try:
        return rename(kind, payload, robot_id)
    except DecodeError:
        return None


def _scan(path: Path) -> tuple[str, bytes | None]:
    """The recorded robot id and its first recorded ``meta`` (None if none)."""
    robot = ""
    for msg in read_recording(path, raw=True):
        robot = robot or robot_id_from_key(msg.key)
        if msg.kind == "meta" and robot_id_from_key(msg.key) == robot:
            return robot, msg.data
    if not robot:
        raise RabicError(f"{path} holds no raw messages: not a recording of `rabic record`")
    return robot, None


class Replayer:
    """Puts the recorded payloads on a session, paced."""

    def __init__(self, session: zenoh.Session, cfg: ReplayConfig) -> None:
        self.session = session
        self.cfg = cfg
        self.source, meta = _scan(cfg.path)
        self.robot = cfg.robot_id or self.source
        self.keys = RobotKeys.for_robot(self.robot)
        self.stats = ReplayStats()
        self._stop = threading.Event()
        self._meta: bytes | None = None
        if meta is not None and "meta" in cfg.kinds:
            self._meta = meta if self.robot == self.source else _renamed_or_none("meta", meta, self.robot)

    def check_no_live_robot(self) -> None:
        """Refuse when a robot with the target id is alive.

        Raises:
            ReplayRefused: its liveliness token answered.
        """
        for reply in self.session.liveliness().get(self.keys.alive, timeout=1.0):
            if reply.ok is not None:
                raise ReplayRefused(
                    f"robot {self.robot!r} is alive on this network: a replay onto its keys would "
                    f"mix with it (and send it commands); replay under another id with --robot NEWID"
                )

    def stop(self) -> None:
        """End :meth:`run` early."""
        self._stop.set()

    def _on_meta(self, query: zenoh.Query) -> None:
        if self._meta is not None:
            query.reply(self.keys.meta, self._meta)

    def _wait_for_subscriber(self, pubs: list[zenoh.Publisher]) -> None:
        """Wait (up to ``wait_s``) until someone subscribes to one of the keys, so that a
        dashboard or recorder started alongside sees the replay from its beginning."""
        deadline = time.monotonic() + self.cfg.wait_s
        while not any(publisher_matched(p) for p in pubs):
            if time.monotonic() > deadline or self._stop.wait(0.01):
                log.info("no subscriber to the keys of robot %r yet: replaying anyway", self.robot)
                return

    def _messages(self) -> Iterator[tuple[str, bytes, int]]:
        res = ReadResult()
        for msg in read_recording(self.cfg.path, res, raw=True):
            if robot_id_from_key(msg.key) == self.source and msg.kind in self.cfg.kinds:
                yield msg.kind, msg.data, msg.log_time_ns
        if not res.complete:
            log.warning(
                "%s is truncated (%s): replayed up to its last complete chunk", self.cfg.path, res.error
            )

    def run(self) -> ReplayStats:
        """Publish everything once; returns the counts."""
        cfg, k, s = self.cfg, self.keys, self.session
        # Not the live publishers' QoS (drop when a link's queue is full, real-time priority):
        # a replay is not a control loop, and it must put out every recorded message. With
        # DROP, a 4x replay on a machine with two busy processes lost up to 7 % of its states
        # (tests/integration/test_recording.py). So every put waits for room (the pace slips
        # instead), at the default priority, so that a replay sharing a router with a live loop
        # never pre-empts that loop's states and torques.
        block = zenoh.CongestionControl.BLOCK
        pubs = {
            "state": s.declare_publisher(k.state, express=True, congestion_control=block),
            "command": s.declare_publisher(k.command, express=True, congestion_control=block),
            "telemetry": s.declare_publisher(k.telemetry, congestion_control=block),
            "health": s.declare_publisher(k.health, congestion_control=block),
        }
        meta_q = s.declare_queryable(k.meta, self._on_meta)
        token = s.liveliness().declare_token(k.alive)
        self._wait_for_subscriber(list(pubs.values()))
        renamed = self.robot != self.source
        inv_speed = 0.0 if math.isinf(cfg.speed) else 1.0 / cfg.speed
        t0 = time.monotonic_ns()
        first: int | None = None
        last = 0
        try:
            for kind, payload, log_ns in self._messages():
                if self._stop.is_set():
                    break
                if first is None:
                    first = log_ns
                last = log_ns
                if inv_speed:
                    wait_until(t0 + int((log_ns - first) * inv_speed), spin_ns=50_000)
                if renamed:
                    try:
                        payload = rename(kind, payload, self.robot)
                    except DecodeError:
                        self.stats.skipped[kind] += 1
                        continue
                if kind == "meta":
                    self._meta = payload
                else:
                    pubs[kind].put(payload)
                self.stats.sent[kind] += 1
        finally:
            self.stats.wall_s = (time.monotonic_ns() - t0) * 1e-9
            self.stats.span_s = (last - first) * 1e-9 if first is not None else 0.0
            token.undeclare()
            meta_q.undeclare()
            for pub in pubs.values():
                pub.undeclare()
        return self.stats


def _open(opts: ZenohOptions) -> zenoh.Session:
    """Like a robot, listen on the hub when it is free (so that the dashboard and tools
    meet the replay with no robot running); else join it like any other process."""
    if opts.config_file is None and not opts.listen and not opts.connect and not opts.hub:
        try:
            return open_session(dataclasses.replace(opts, hub=True))
        except SessionOpenError:
            log.info("the hub %s is taken (a robot runs): joining it", opts.hub_endpoint)
    return open_session(opts)


def replay(cfg: ReplayConfig) -> int:
    """Replay the file once; returns the exit code."""
    if not cfg.path.is_file():
        raise ParameterError("file", f"{str(cfg.path)!r} does not exist", "a recording of `rabic record`")
    with _open(cfg.zenoh) as session:
        player = Replayer(session, cfg)
        player.check_no_live_robot()
        log.info(
            "replaying %s (robot %r) as robot %r at %s speed",
            cfg.path,
            player.source,
            player.robot,
            "full" if math.isinf(cfg.speed) else f"{cfg.speed:g}x",
        )
        st = run_until_signal(player.run, player.stop, name="replay")
    sent = ", ".join(f"{kind} {n}" for kind, n in st.sent.items())
    log.info(
        "replayed %d messages (%s) in %.2f s; the recording spans %.2f s; %d skipped (not re-encodable)",
        sum(st.sent.values()),
        sent,
        st.wall_s,
        st.span_s,
        sum(st.skipped.values()),
    )
    return 0
