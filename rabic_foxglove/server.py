"""`rabic foxglove`: every robot on the Zenoh network, live in Foxglove.

A process of its own, fed over Zenoh like the dashboard and serving Foxglove's WebSocket
protocol through ``foxglove-sdk`` (the protocol, the per-client queues and the encoding
are the SDK's, in Rust). It subscribes to each robot's decimated ``monitor`` stream
(50 Hz), its ``telemetry`` (≤ 50 Hz) and ``health`` (10 Hz): the 1 kHz ``state`` never
reaches this process. Zenoh's threads fill bounded rings; one loop drains them ``rate_hz``
times a second, poses the robot's model with ``mj_kinematics`` for each monitored state and
logs the messages of :mod:`rabic_foxglove.messages`. A ring drops its oldest entries when
full, so a slow loop never blocks Zenoh, and nothing here runs in, or waits for, the
control loop.

Robots are discovered (liveliness tokens and ``meta``), one namespace per robot id. A robot
whose model cannot be rebuilt locally still gets its joint, torque, tracking, adaptive and
health channels, without the 3D ones (logged once). The geometry (``/{robot}/scene``) is
sent again whenever a client subscribes to it.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time
from typing import Any

import foxglove
import numpy as np
import zenoh
from foxglove.channels import FrameTransformsChannel, JointStatesChannel, SceneUpdateChannel
from foxglove.websocket import ChannelView, Client, ServerListener

from rabic_contract.codec import RejectCounter, decode_health, decode_state, decode_telemetry
from rabic_contract.discovery import Discovery
from rabic_contract.errors import DecodeError
from rabic_contract.keys import RobotKeys
from rabic_contract.proc import run_until_signal
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import RobotMeta
from rabic_contract.zenoh_config import open_session
from rabic_foxglove import messages as fm
from rabic_foxglove.config import FoxgloveConfig
from rabic_scenarios.scene_model import SceneModel, SceneUnavailable, scene_for_meta

log = logging.getLogger("rabic.foxglove")

MONITOR_RING = 64
"""Monitored states kept between two drains (1.3 s at 50 Hz)."""
TELEMETRY_RING = 64
HEALTH_RING = 32


def _json_channel(topic: str, schema_name: str, ctx: foxglove.Context) -> foxglove.Channel:
    schema = foxglove.Schema(name=schema_name, encoding="jsonschema", data=fm.JSON_SCHEMAS[schema_name])
    return foxglove.Channel(topic, schema=schema, message_encoding="json", context=ctx)


class RobotBridge:
    """One robot: its Zenoh subscriptions and its Foxglove channels.

    Attributes:
        meta: the robot's description.
        topics: its Foxglove topics.
        scene: its local model (None when it cannot be rebuilt: no 3D channels).
        counts: messages sent per topic.
        rejected: undecodable payloads by reason.
    """

    def __init__(self, session: zenoh.Session, meta: RobotMeta, ctx: foxglove.Context) -> None:
        """Subscribe to the robot's streams and advertise its channels."""
        self.meta = meta
        self.topics = fm.RobotTopics.for_robot(meta.robot_id)
        self.keys = RobotKeys.for_robot(meta.robot_id)
        self.counts: dict[str, int] = {}
        self.rejected = RejectCounter()
        self._rlog = RateLimitedLog(log, period_s=10.0)
        self.scene: SceneModel | None = None
        try:
            self.scene = scene_for_meta(meta)
            if not self.scene.matches_robot:
                log.warning(
                    "robot %r: the local model (%s) hashes differently from the robot's; poses may differ",
                    meta.robot_id,
                    self.scene.label,
                )
        except SceneUnavailable as exc:
            log.warning("robot %r: no 3D view (%s); its other channels are served", meta.robot_id, exc)
        t = self.topics
        self._transforms: FrameTransformsChannel | None = None
        self._scene_ch: SceneUpdateChannel | None = None
        if self.scene is not None:
            self._transforms = FrameTransformsChannel(t.transforms, context=ctx)
            self._scene_ch = SceneUpdateChannel(t.scene, context=ctx)
        self._joints = JointStatesChannel(t.joint_states, context=ctx)
        self._json = {topic: _json_channel(topic, name, ctx) for topic, name in t.json_topics().items()}
        self.scene_wanted = threading.Event()
        self.scene_wanted.set()
        self._last_t_ns = 0
        self._subs = [
            session.declare_subscriber(self.keys.monitor, zenoh.handlers.RingChannel(MONITOR_RING)),
            session.declare_subscriber(self.keys.telemetry, zenoh.handlers.RingChannel(TELEMETRY_RING)),
            session.declare_subscriber(self.keys.health, zenoh.handlers.RingChannel(HEALTH_RING)),
        ]

    def _count(self, topic: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _log_json(self, topic: str, msg: dict[str, Any], t_ns: int) -> None:
        ch = self._json[topic]
        if ch.has_sinks():
            ch.log(msg, log_time=t_ns)
            self._count(topic)

    def _rejected(self, what: str, exc: DecodeError) -> None:
        self.rejected.add(exc)
        self._rlog.warning(f"{what}:{exc.reason}", "dropped %s from %r: %s", what, self.meta.robot_id, exc)

    def send_scene(self) -> None:
        """(Re)send the geometry (to every client subscribed to it)."""
        self.scene_wanted.clear()
        if self.scene is not None and self._scene_ch is not None:
            self._scene_ch.log(
                fm.scene_update(self.scene, self.topics, self._last_t_ns), log_time=self._last_t_ns
            )
            self._count(self.topics.scene)

    def drain(self) -> int:
        """Send what arrived since the last call: every monitored state, telemetry and health
        message, in order per stream. Returns the number of payloads taken."""
        taken = 0
        mon, tel, hea = self._subs
        dof = self.meta.dof
        while (sample := mon.try_recv()) is not None:
            taken += 1
            try:
                self._state(decode_state(sample.payload.to_bytes(), dof).state)
            except DecodeError as exc:
                self._rejected("monitor", exc)
        while (sample := tel.try_recv()) is not None:
            taken += 1
            try:
                self._telemetry(decode_telemetry(sample.payload.to_bytes(), dof))
            except DecodeError as exc:
                self._rejected("telemetry", exc)
        while (sample := hea.try_recv()) is not None:
            taken += 1
            try:
                h = decode_health(sample.payload.to_bytes())
            except DecodeError as exc:
                self._rejected("health", exc)
                continue
            t_ns = fm.seconds_to_ns(h.tick * self.meta.period_s)
            self._log_json(self.topics.health, fm.health(h, t_ns), t_ns)
        if self.scene_wanted.is_set():
            self.send_scene()
        return taken

    def _state(self, st: Any) -> None:
        t_ns = fm.seconds_to_ns(st.time_s)
        self._last_t_ns = t_ns
        t = self.topics
        if self.scene is not None and self._transforms is not None:
            # every state, watched or not: the WMM's odometry integrates the wheel angles
            self.scene.set_joints(np.asarray(st.q_rad), st.tick)
            if self._transforms.has_sinks():
                self._transforms.log(fm.frame_transforms(self.scene, t, t_ns), log_time=t_ns)
                self._count(t.transforms)
        if self._joints.has_sinks():
            self._joints.log(fm.joint_states(self.meta, st, t_ns), log_time=t_ns)
            self._count(t.joint_states)
        self._log_json(t.torques, fm.torques(st, t_ns), t_ns)

    def _telemetry(self, msg: Any) -> None:
        t_ns = fm.seconds_to_ns(msg.time_s)
        self._log_json(self.topics.tracking, fm.tracking(msg, t_ns), t_ns)
        if msg.phi_hat is not None and msg.psi_hat is not None:
            self._log_json(
                self.topics.adaptive,
                fm.adaptive(self.meta.joint_names, msg.phi_hat, msg.psi_hat, msg.tick, msg.time_s, t_ns),
                t_ns,
            )

    def close(self) -> None:
        """Undeclare the subscriptions and close (unadvertise) the channels."""
        for sub in self._subs:
            with contextlib.suppress(zenoh.ZError):
                sub.undeclare()
        channels: list[Any] = [self._joints, *self._json.values()]
        channels += [c for c in (self._transforms, self._scene_ch) if c is not None]
        for ch in channels:
            ch.close()


class _Listener(ServerListener):
    """The server's callbacks (on the SDK's threads): log clients, resend the geometry."""

    def __init__(self, bridge: FoxgloveBridge) -> None:
        self._bridge = bridge

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        log.info("client %d subscribed to %s", client.id, channel.topic)
        self._bridge.on_subscribe(channel.topic)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        log.debug("client %d unsubscribed from %s", client.id, channel.topic)


class FoxgloveBridge:
    """Discovery plus one :class:`RobotBridge` per robot, drained by :meth:`run`."""

    def __init__(self, cfg: FoxgloveConfig, session: zenoh.Session, ctx: foxglove.Context) -> None:
        self.cfg = cfg
        self.session = session
        self.ctx = ctx
        self.robots: dict[str, RobotBridge] = {}
        self._failed: dict[str, RobotMeta] = {}
        self.discovery = Discovery(session)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._rlog = RateLimitedLog(log, period_s=10.0)

    def on_subscribe(self, topic: str) -> None:
        """A client subscribed to ``topic``: resend the geometry if it is a scene topic."""
        with self._lock:
            for r in self.robots.values():
                if r.topics.scene == topic:
                    r.scene_wanted.set()

    def sync(self) -> None:
        """Add the robots discovered; rebuild one whose ``meta`` changed (a restart with
        another scene)."""
        wanted = [self.cfg.robot_id] if self.cfg.robot_id is not None else self.discovery.robots()
        for robot_id in wanted:
            meta = self.discovery.meta(robot_id)
            if meta is None:
                continue
            current = self.robots.get(robot_id)
            if (current is not None and current.meta == meta) or self._failed.get(robot_id) == meta:
                continue
            if current is not None:
                log.info("robot %r changed its meta (scene %r): rebuilding", robot_id, meta.scene)
                current.close()
                with self._lock:
                    del self.robots[robot_id]
            try:
                bridge = RobotBridge(self.session, meta, self.ctx)
            except Exception as exc:  # once per meta: a robot we cannot serve leaves the others
                log.warning("robot %r (%s): not served: %r", robot_id, meta.model, exc)
                self._failed[robot_id] = meta
                continue
            log.info("serving robot %r (%s, scene %r)", robot_id, meta.model, meta.scene)
            with self._lock:
                self.robots[robot_id] = bridge

    def step(self) -> None:
        """One round: discovery, then every robot's rings (a failing robot leaves the others
        served)."""
        self.sync()
        for robot_id, r in list(self.robots.items()):
            try:
                r.drain()
            except Exception as exc:
                self._rlog.warning(f"drain:{robot_id}", "robot %r: update failed: %r", robot_id, exc)
                log.debug("update failure", exc_info=True)

    def run(self) -> None:
        """Drain at ``rate_hz`` until :meth:`stop` (absolute deadlines, no burst after a stall)."""
        period = 1.0 / self.cfg.rate_hz
        next_t = time.monotonic()
        while not self._stop.wait(max(0.0, next_t - time.monotonic())):
            next_t += period
            now = time.monotonic()
            if next_t < now:
                next_t = now + period
            self.step()

    def stop(self) -> None:
        """End :meth:`run` (from a signal handler or another thread)."""
        self._stop.set()

    def close(self) -> None:
        """Stop discovery and close every robot's subscriptions and channels."""
        self.discovery.close()
        for r in self.robots.values():
            r.close()
        self.robots.clear()


def run(cfg: FoxgloveConfig) -> int:
    """Serve until SIGINT/SIGTERM."""
    ctx = foxglove.Context()
    with open_session(cfg.zenoh) as session:
        bridge = FoxgloveBridge(cfg, session, ctx)
        server = foxglove.start_server(
            name="rabic-hil", host=cfg.host, port=cfg.port, server_listener=_Listener(bridge), context=ctx
        )
        try:
            # One write: a line split by a log line from another thread is not parseable.
            sys.stdout.write(f"foxglove listening on ws://{cfg.host}:{server.port}\n")
            sys.stdout.flush()
            log.info("foxglove server on ws://%s:%d (zenoh session %s)", cfg.host, server.port, session.zid())
            run_until_signal(bridge.run, bridge.stop, name="foxglove")
        finally:
            bridge.close()
            server.stop()
    return 0
