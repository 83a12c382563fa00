"""The Foxglove channels of :mod:`rabic_foxglove.messages` in MCAP files, alongside the
existing ones: opening a recording in Foxglove shows the robot in 3D and every stream
plots without configuration.

Two writers, both into an open ``mcap.writer.Writer`` of the file's owner (the file keeps
its JSON and raw channels: ``rabic replay`` and the ``mcap`` readers see what they saw):

- :class:`RecorderChannels`, the recorder's tap (`rabic record`): fed every decoded
  message in arrival order; stamped with the recording's log time (the recorder's
  ``CLOCK_MONOTONIC`` at arrival), so the Foxglove channels share the file's time axis.
  By default it takes the states the robot also puts on ``monitor`` (``seq % 20 == 0``:
  50 Hz, what the live view shows; ``every=1`` takes all): a state's transforms, joint
  states and torques cost about 7× its JSON conversion on the recorder's one writer
  thread (2.7 ms against 0.38 ms per state on the loaded 2-core VM), which at 1 kHz
  would fall behind the stream. The JSON and raw channels keep every state. When the
  writer thread runs behind anyway (a message older than ``max_lag_s`` when its turn
  comes: a loaded machine, the model being built, the drain after a stop), the Foxglove
  channels skip messages until it has caught up (counted, logged): the recorder's own
  channels never wait for them. States that arrive before the robot's ``meta`` (normally
  the first few) get no Foxglove messages: the joint names and the model come with it
  (the model is rebuilt on a thread of its own; until it is, states get no transforms).
- :func:`write_run_channels`, for the scenario runs' ``log.mcap``: every step, stamped
  with the simulated time like the run's JSON channels.

Protobuf schemas come from the SDK (``get_schema()``), messages are encoded with
``encode()``: nothing of the encoding is written by hand.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

import numpy as np
from foxglove.messages import FrameTransforms, JointStates, SceneUpdate
from mcap.writer import Writer

from rabic_contract.errors import ParameterError
from rabic_contract.keys import MONITOR_DECIMATION
from rabic_contract.messages import HealthMsg, MetaMsg, StateMsg, TelemetryMsg
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import RobotMeta, RobotState
from rabic_foxglove import messages as fm
from rabic_scenarios.runlog import RunLog
from rabic_scenarios.scene_model import SceneModel, SceneUnavailable, scene_for_meta

log = logging.getLogger("rabic.foxglove.recording")

TYPED_DECIMATION = 10
"""A scenario log's ``rabic.*`` channels take every 10th step (100 Hz: the plots); its
transforms and joint states take every step, its ``/state`` and ``/controller`` JSON too."""

_PROTOBUF: dict[str, Any] = {"transforms": FrameTransforms, "scene": SceneUpdate, "joint_states": JointStates}


class McapChannels:
    """One robot's Foxglove channels in an MCAP writer (registered at once; the 3D ones
    stay empty for a model that cannot be rebuilt locally)."""

    def __init__(self, writer: Writer, robot_id: str) -> None:
        """Register the schemas and channels of ``robot_id`` in ``writer``."""
        self._w = writer
        self.topics = fm.RobotTopics.for_robot(robot_id)
        self.count = 0
        self._ch: dict[str, int] = {}
        for name, cls in _PROTOBUF.items():
            s = cls.get_schema()
            sid = writer.register_schema(name=s.name, encoding=s.encoding, data=s.data)
            topic = getattr(self.topics, name)
            self._ch[topic] = writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=sid)
        for topic, schema_name in self.topics.json_topics().items():
            sid = writer.register_schema(
                name=schema_name, encoding="jsonschema", data=fm.JSON_SCHEMAS[schema_name]
            )
            self._ch[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._seq: dict[str, int] = dict.fromkeys(self._ch, 0)

    def write(self, topic: str, msg: Any, t_ns: int) -> None:
        """Append one message (a Foxglove schema object or a ``rabic.*`` dict) at ``t_ns``."""
        data = (
            json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
            if isinstance(msg, dict)
            else msg.encode()
        )
        seq = self._seq[topic]
        self._seq[topic] = seq + 1
        self._w.add_message(
            channel_id=self._ch[topic], log_time=t_ns, publish_time=t_ns, data=data, sequence=seq & 0xFFFFFFFF
        )
        self.count += 1

    def write_scene(self, scene: SceneModel, t_ns: int) -> None:
        """The geometry, and the transforms of the pose the scene is in."""
        self.write(self.topics.scene, fm.scene_update(scene, self.topics, t_ns), t_ns)


def _scene(meta: RobotMeta) -> SceneModel | None:
    try:
        return scene_for_meta(meta)
    except SceneUnavailable as exc:
        log.warning("robot %r: no 3D channels in the recording (%s)", meta.robot_id, exc)
        return None


class RecorderChannels:
    """The recorder's tap: Foxglove channels from the decoded messages (see the module
    docstring). Called on the recorder's writer thread only."""

    def __init__(
        self, writer: Writer, robot_id: str, every: int = MONITOR_DECIMATION, max_lag_s: float = 1.0
    ) -> None:
        """Register the channels of ``robot_id`` in the recording's ``writer``; take the
        states whose ``seq`` is a multiple of ``every`` (>= 1); skip messages that waited
        longer than ``max_lag_s`` [s] for the writer."""
        if every < 1:
            raise ParameterError("every", f"got {every}", "an integer >= 1 (1: every state)")
        self.every = every
        self.max_lag_ns = int(max_lag_s * 1e9)
        self.skipped = 0
        self.channels = McapChannels(writer, robot_id)
        self.meta: RobotMeta | None = None
        self.scene: SceneModel | None = None
        self._building: threading.Thread | None = None
        self._built: list[SceneModel | None] = []
        self._rlog = RateLimitedLog(log, period_s=10.0)

    def _build(self, meta: RobotMeta) -> None:
        """Rebuild the robot's model off the writer thread (it takes a while: the writer
        must not stall the recording for it)."""
        self._built.append(_scene(meta))

    def _take_scene(self, log_ns: int) -> None:
        """Adopt the model once it is built, and write the geometry."""
        if self._building is not None and not self._building.is_alive() and self._built:
            self.scene = self._built.pop()
            self._building = None
            if self.scene is not None:
                self.channels.write_scene(self.scene, log_ns)

    def write(self, kind: str, msg: Any, log_ns: int) -> None:
        """One accepted message of ``kind`` (``state``, ``command``, ``telemetry``, ``health``,
        ``meta``), received at ``log_ns``."""
        ch, topics = self.channels, self.channels.topics
        if isinstance(msg, MetaMsg):
            if msg.meta != self.meta and self._building is None:
                self.meta = msg.meta
                self.scene = None
                self._building = threading.Thread(
                    target=self._build, args=(msg.meta,), name="record-foxglove-model", daemon=True
                )
                self._building.start()
            return
        self._take_scene(log_ns)
        if isinstance(msg, StateMsg) and msg.seq % self.every:
            return
        lag_ns = time.monotonic_ns() - log_ns
        if lag_ns > self.max_lag_ns:
            self.skipped += 1
            self._rlog.warning(
                "behind",
                "the recorder runs %.2f s behind: Foxglove channels skip messages until it catches up "
                "(%d so far; the rabic channels keep everything)",
                lag_ns * 1e-9,
                self.skipped,
            )
            return
        meta = self.meta
        if meta is None:
            self._rlog.warning("no-meta", "no Foxglove messages for %s before the robot's meta", kind)
            return
        if isinstance(msg, StateMsg):
            st = msg.state
            if self.scene is not None:
                self.scene.set_joints(np.asarray(st.q_rad), st.tick)
                ch.write(topics.transforms, fm.frame_transforms(self.scene, topics, log_ns), log_ns)
            ch.write(topics.joint_states, fm.joint_states(meta, st, log_ns), log_ns)
            ch.write(topics.torques, fm.torques(st, log_ns), log_ns)
        elif isinstance(msg, TelemetryMsg):
            ch.write(topics.tracking, fm.tracking(msg, log_ns), log_ns)
            if msg.phi_hat is not None and msg.psi_hat is not None:
                ch.write(
                    topics.adaptive,
                    fm.adaptive(meta.joint_names, msg.phi_hat, msg.psi_hat, msg.tick, msg.time_s, log_ns),
                    log_ns,
                )
        elif isinstance(msg, HealthMsg):
            ch.write(topics.health, fm.health(msg, log_ns), log_ns)


def write_run_channels(writer: Writer, run_log: RunLog, meta: RobotMeta, controller: str) -> int:
    """A scenario run as Foxglove channels: the transforms of every link and the joint
    states at every step, torques, tracking and, for RABIC (``controller == "rabic"``),
    the adaptive parameters every :data:`TYPED_DECIMATION` steps; stamped with the
    simulated time [ns since the start]. Returns the message count."""
    ch = McapChannels(writer, meta.robot_id)
    topics = ch.topics
    scene = _scene(meta)
    names = meta.joint_names
    if scene is not None:
        ch.write_scene(scene, 0)
    adaptive = controller == "rabic"
    st = RobotState(dof=meta.dof)
    for k in range(run_log.steps):
        t_s = float(run_log.t_s[k])
        t_ns = fm.seconds_to_ns(t_s)
        st.tick, st.time_s = k, t_s
        st.q_rad, st.dq_rad_per_s = run_log.q[k], run_log.dq[k]
        st.tau_cmd_Nm, st.tau_measured_Nm = run_log.tau_applied[k], run_log.tau_measured[k]
        st.tau_ext_Nm = run_log.tau_ext[k]
        st.contact_force_N, st.torque_limited = (
            float(run_log.contact_force[k]),
            bool(run_log.torque_limited[k]),
        )
        if scene is not None:
            scene.set_joints(run_log.q[k], k)
            ch.write(topics.transforms, fm.frame_transforms(scene, topics, t_ns), t_ns)
        ch.write(topics.joint_states, fm.joint_states(meta, st, t_ns), t_ns)
        if k % TYPED_DECIMATION:
            continue
        ch.write(topics.torques, fm.torques(st, t_ns), t_ns)
        ch.write(
            topics.tracking,
            fm.tracking_row(
                k,
                t_s,
                controller,
                "",
                run_log.theta_r[k] - run_log.q[k],
                run_log.theta_d[k] - run_log.q[k],
                run_log.theta_d[k],
                run_log.theta_r[k],
                run_log.tau_cmd[k],
                t_ns,
            ),
            t_ns,
        )
        if adaptive:
            ch.write(
                topics.adaptive,
                fm.adaptive(names, run_log.phi_hat[k], run_log.psi_hat[k], k, t_s, t_ns),
                t_ns,
            )
    return ch.count
