"""`rabic foxglove` with real processes: an emulator, a controller, the Foxglove server and
real WebSocket clients on free ports.

What is checked: the advertised channels and their schemas; that the transforms are the
robot's own kinematics at the state of that tick (decoded values against a local pose of
the state the test received on ``monitor`` itself); the geometry; that a robot with an
unknown model, garbage on a stream, a client vanishing mid-stream and a second client
leave everything else served. Bounds are generous (a shared 2-core VM).
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from typing import Any

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
pytest.importorskip("google.protobuf")

from rabic_contract.client import fetch_meta
from rabic_contract.codec import decode_state, encode_meta, encode_state
from rabic_contract.keys import MONITOR_DECIMATION, RobotKeys
from rabic_contract.messages import MetaMsg, StateMsg
from rabic_contract.proc import free_port, rabic_argv
from rabic_contract.robot import RobotMeta, RobotState
from rabic_foxglove.messages import JSON_SCHEMAS, RobotTopics
from rabic_recorder.recorder import read_recording
from rabic_scenarios.scene_model import scene_for_meta
from tests.integration.conftest import Collector, wait_for
from tests.integration.foxglove_client import SUBPROTOCOLS, FoxgloveClient, message_class

pytestmark = pytest.mark.integration

FR3 = RobotTopics.for_robot("fr3")
EXPECTED_SCHEMAS = {
    FR3.transforms: ("foxglove.FrameTransforms", "protobuf"),
    FR3.scene: ("foxglove.SceneUpdate", "protobuf"),
    FR3.joint_states: ("foxglove.JointStates", "protobuf"),
    FR3.torques: ("rabic.JointTorques", "json"),
    FR3.tracking: ("rabic.Tracking", "json"),
    FR3.adaptive: ("rabic.Adaptive", "json"),
    FR3.health: ("rabic.Health", "json"),
}
POSE_TOL = 1e-9
"""Server and test run the same float64 kinematics on the same q: equal up to rounding."""


def _start(spawn, hub: str):
    spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, "--miss-limit", "100000")
    spawn("controller", "controller", "--robot", "fr3", "--hub", hub)
    port = free_port()
    fox = spawn("foxglove", "foxglove", "--hub", hub, "--port", str(port))
    fox.wait_output(f"foxglove listening on ws://127.0.0.1:{port}", 60.0)
    return fox, f"ws://127.0.0.1:{port}"


def _states_by_time(zsession: zenoh.Session, dof: int) -> tuple[Collector, object]:
    monitor = Collector(lambda b: decode_state(b, dof))
    sub = zsession.declare_subscriber(RobotKeys.for_robot("fr3").monitor, monitor)
    return monitor, sub


def test_transforms_follow_q_with_the_advertised_schemas(spawn, hub, zsession) -> None:
    monitor, _sub = _states_by_time(zsession, 7)
    _fox, url = _start(spawn, hub)
    meta = fetch_meta(zsession, "fr3", 30.0)
    local = scene_for_meta(meta)
    links = [b.name for b in local.moving_bodies]
    with FoxgloveClient(url) as client:
        assert client.subprotocol in SUBPROTOCOLS
        by_topic = client.wait_channels(set(EXPECTED_SCHEMAS), 60.0)
        for topic, (schema_name, encoding) in EXPECTED_SCHEMAS.items():
            c = by_topic[topic]
            assert (c["schemaName"], c["encoding"]) == (schema_name, encoding), c
            if encoding == "json":
                assert c["schemaEncoding"] == "jsonschema"
                assert (
                    c["schema"].encode() == JSON_SCHEMAS[schema_name]
                    or c["schema"] == JSON_SCHEMAS[schema_name].decode()
                )
            else:
                assert c["schemaEncoding"] == "protobuf" and c["schema"], c
        client.subscribe({FR3.transforms, FR3.scene, FR3.joint_states, FR3.tracking, FR3.health})
        got: list = []
        wait_for(
            lambda: (
                got.extend(client.pump(0.2))
                or (
                    sum(r.topic == FR3.transforms for r in got) >= 40
                    and any(r.topic == FR3.health for r in got)
                )
            ),
            60.0,
            "40 transforms and a health message",
        )
    states = {round(m.state.time_s * 1e9): m.state for m in monitor.snapshot()}
    transforms = [r for r in got if r.topic == FR3.transforms]
    matched = 0
    first_q = None
    moved = 0.0
    for r in transforms:
        t_ns = r.msg.transforms[0].timestamp.seconds * 1_000_000_000 + r.msg.transforms[0].timestamp.nanos
        assert r.log_time_ns == t_ns, "log time is the robot time of the state"
        st = states.get(t_ns)
        if st is None:  # the test's own subscription may have joined later than the server's
            continue
        local.set_joints(np.asarray(st.q_rad), st.tick)
        pos, quat = local.poses()
        assert [tf.child_frame_id for tf in r.msg.transforms] == [f"fr3/{n}" for n in links]
        assert {tf.parent_frame_id for tf in r.msg.transforms} == {"fr3/world"}
        got_pos = np.array(
            [[tf.translation.x, tf.translation.y, tf.translation.z] for tf in r.msg.transforms]
        )
        got_wxyz = np.array(
            [[tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z] for tf in r.msg.transforms]
        )
        np.testing.assert_allclose(got_pos, pos, atol=POSE_TOL)
        np.testing.assert_allclose(got_wxyz, quat, atol=POSE_TOL)
        matched += 1
        first_q = st.q_rad if first_q is None else first_q
        moved = max(moved, float(np.max(np.abs(np.asarray(st.q_rad) - first_q))))
    assert matched >= 20, f"only {matched} of {len(transforms)} transforms matched a monitored state"
    assert moved > 1e-4, "the robot moved during the window (scenario D sweeps joint 1)"
    js = [r for r in got if r.topic == FR3.joint_states]
    assert js and [j.name for j in js[-1].msg.joints] == list(meta.joint_names)
    for r in js:
        st = states.get(r.log_time_ns)
        if st is not None:
            assert [j.position for j in r.msg.joints] == pytest.approx(list(st.q_rad), abs=0.0)
    scenes = [r for r in got if r.topic == FR3.scene]
    assert scenes, "the geometry is sent when a client subscribes"
    ids = {e.id for e in scenes[0].msg.entities}
    assert ids == {f"fr3/{b.name}" for b in local.bodies}
    assert all(r.msg["controller"] == "rabic" for r in got if r.topic == FR3.tracking)


def _ghost_meta() -> RobotMeta:
    return RobotMeta(
        robot_id="ghost",
        model="ur5",
        joint_names=tuple(f"j{i}" for i in range(6)),
        tau_max_Nm=(150.0,) * 6,
        tau_rate_max_Nm_per_s=(1000.0,) * 6,
        q_min_rad=(-3.0,) * 6,
        q_max_rad=(3.0,) * 6,
        dq_max_rad_per_s=(2.0,) * 6,
        scene="free",
    )


def test_bad_input_and_clients_leave_the_others_served(spawn, hub, zsession) -> None:
    ghost = _ghost_meta()
    keys = RobotKeys.for_robot("ghost")
    meta_payload = encode_meta(MetaMsg(seq=0, t_send_ns=1, meta=ghost))
    queryable = zsession.declare_queryable(keys.meta, lambda q: q.reply(keys.meta, meta_payload))
    token = zsession.liveliness().declare_token(keys.alive)
    fox, url = _start(spawn, hub)
    gt = RobotTopics.for_robot("ghost")
    try:
        with FoxgloveClient(url) as first, FoxgloveClient(url) as second:
            first.wait_channels({FR3.transforms, gt.joint_states, gt.torques}, 60.0)
            second.wait_channels({FR3.transforms}, 30.0)
            assert gt.transforms not in {c["topic"] for c in first.channels.values()}, "no 3D without a model"
            first.subscribe({FR3.transforms, gt.joint_states})
            second.subscribe({FR3.transforms, FR3.scene})
            # the ghost robot's states (until the subscription has reached the server), and
            # garbage on fr3's monitor stream
            pub = zsession.declare_publisher(keys.monitor)
            zsession.put(RobotKeys.for_robot("fr3").monitor, b"\x00not msgpack")
            a: list = []
            tick = [0]

            def ghost_and_fr3_seen() -> bool:
                k = tick[0] = tick[0] + 1
                st = RobotState(dof=6, tick=k, time_s=k * 1e-3, q_rad=np.full(6, 0.01 * k))
                pub.put(encode_state(StateMsg("ghost", k, time.monotonic_ns(), st)))
                a.extend(first.pump(0.2))
                topics = {r.topic for r in a}
                return gt.joint_states in topics and FR3.transforms in topics

            wait_for(ghost_and_fr3_seen, 60.0, "the unknown model's joints and fr3's transforms")
            # the first client vanishes mid-stream (no close handshake): the second goes on
            first.ws.socket.close()
            second.pump(0.5)
            b = second.pump(2.0)
            assert sum(r.topic == FR3.transforms for r in b) >= 10, "the second client is still served"
        # and a client connecting afterwards gets the geometry and the stream
        with FoxgloveClient(url) as third:
            third.wait_channels({FR3.transforms, FR3.scene}, 30.0)
            third.subscribe({FR3.transforms, FR3.scene})
            got: list = []
            wait_for(
                lambda: got.extend(third.pump(0.2)) or sum(r.topic == FR3.transforms for r in got) >= 10,
                30.0,
                "transforms after a client vanished",
            )
            assert any(r.topic == FR3.scene for r in got)
        assert fox.alive
        out = fox.output()
        assert out.count("robot 'ghost': no 3D view") == 1, out
        assert "dropped monitor from 'fr3'" in out
    finally:
        token.undeclare()
        queryable.undeclare()


def test_two_clients_at_once_get_the_same_stream(spawn, hub) -> None:
    _fox, url = _start(spawn, hub)
    with FoxgloveClient(url) as a, FoxgloveClient(url) as b:
        for c in (a, b):
            c.wait_channels({FR3.transforms}, 60.0)
            c.subscribe({FR3.transforms})
        got_a: list = []
        got_b: list = []

        def enough() -> bool:
            got_a.extend(a.pump(0.1))
            got_b.extend(b.pump(0.1))
            return len(got_a) >= 25 and len(got_b) >= 25

        wait_for(enough, 60.0, "25 transforms on both clients")
    times_a = {r.log_time_ns for r in got_a}
    times_b = {r.log_time_ns for r in got_b}
    assert len(times_a & times_b) >= 10, "both clients see the same states"


# ---------------------------------------------------------------- recordings


def _foxglove_messages(path) -> tuple[dict[str, tuple[str, str]], dict[str, list[tuple[int, Any]]]]:
    """topic -> (schema name, message encoding), and topic -> [(log time, decoded)] of the
    Foxglove channels of an MCAP file, read with the ``mcap`` reader."""
    schemas: dict[str, tuple[str, str]] = {}
    msgs: dict[str, list[tuple[int, Any]]] = {}
    classes: dict[int, Any] = {}
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            parts = channel.topic.split("/")  # the Foxglove ones: /{robot}/{stream}
            if schema is None or len(parts) != 3 or parts[1] in ("rabic", "raw"):
                continue
            schemas[channel.topic] = (schema.name, channel.message_encoding)
            if channel.message_encoding == "protobuf":
                cls = classes.get(schema.id) or classes.setdefault(
                    schema.id, message_class(schema.name, schema.data)
                )
                decoded = cls.FromString(message.data)
            else:
                decoded = json.loads(message.data)
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return schemas, msgs


def _check_transforms(transforms, q_by_tick, local, links) -> int:
    """Every transforms message names every link and equals the local kinematics of the
    recorded q of its tick. Returns how many were checked."""
    for tick, (t_ns, msg) in enumerate(transforms):
        assert [tf.child_frame_id for tf in msg.transforms] == [f"fr3/{n}" for n in links], t_ns
        q = q_by_tick[tick]
        local.set_joints(np.asarray(q), tick)
        pos, quat = local.poses()
        got = np.array([[tf.translation.x, tf.translation.y, tf.translation.z] for tf in msg.transforms])
        np.testing.assert_allclose(got, pos, atol=POSE_TOL)
        wxyz = np.array(
            [[tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z] for tf in msg.transforms]
        )
        np.testing.assert_allclose(wxyz, quat, atol=POSE_TOL)
    return len(transforms)


def test_scenario_log_has_transforms_of_every_link_at_every_tick(tmp_path) -> None:
    out = tmp_path / "runs"
    done = subprocess.run(
        rabic_argv("scenario", "run", "D", "--duration", "1.0", "--out", str(out)),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    path = out / "D" / "log.mcap"
    schemas, msgs = _foxglove_messages(path)
    assert schemas == {
        "/fr3/transforms": ("foxglove.FrameTransforms", "protobuf"),
        "/fr3/scene": ("foxglove.SceneUpdate", "protobuf"),
        "/fr3/joint_states": ("foxglove.JointStates", "protobuf"),
        "/fr3/torques": ("rabic.JointTorques", "json"),
        "/fr3/tracking": ("rabic.Tracking", "json"),
        "/fr3/adaptive": ("rabic.Adaptive", "json"),
    }
    # the run's own JSON /state channel: q per tick (the reference for the transforms)
    q_by_tick = {}
    with open(path, "rb") as fh:
        for _s, _c, m in make_reader(fh).iter_messages(topics=["/state"]):
            st = json.loads(m.data)
            q_by_tick[st["tick"]] = st["q"]
    steps = len(q_by_tick)
    assert steps == 1000, "1 s of 1 ms steps"
    transforms = msgs["/fr3/transforms"]
    assert len(transforms) == steps, "one FrameTransforms per recorded tick"
    assert all(abs(t - k * 1_000_000) <= 1 for k, (t, _) in enumerate(transforms)), "stamped with sim time"
    meta_json = json.loads((out / "D" / "metrics.json").read_text())
    local = scene_for_meta(
        RobotMeta(
            robot_id="fr3",
            model=meta_json["robot"],
            joint_names=tuple(meta_json["joint_names"]),
            tau_max_Nm=(1.0,) * 7,
            tau_rate_max_Nm_per_s=(1.0,) * 7,
            q_min_rad=(-1.0,) * 7,
            q_max_rad=(1.0,) * 7,
            dq_max_rad_per_s=(1.0,) * 7,
            scene="D",
        )
    )
    links = [b.name for b in local.moving_bodies]
    assert _check_transforms(transforms, q_by_tick, local, links) == steps
    assert len(msgs["/fr3/joint_states"]) == steps
    (scene,) = msgs["/fr3/scene"]
    assert {e.id for e in scene[1].entities} == {f"fr3/{b.name}" for b in local.bodies}
    assert msgs["/fr3/tracking"] and msgs["/fr3/adaptive"], "typed streams (100 Hz)"
    assert len(msgs["/fr3/adaptive"][0][1]["phi_hat"]) == 7


def test_rabic_record_writes_the_foxglove_channels_and_replay_still_works(
    spawn, hub, zsession, tmp_path
) -> None:
    out = tmp_path / "rec.mcap"
    rec = spawn("recorder", "record", "--robot", "fr3", "--out", str(out), "--hub", hub, "--foxglove")
    rec.wait_output("recording robot 'fr3'", 30.0)
    monitor, _sub = _states_by_time(zsession, 7)
    spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, "--miss-limit", "100000")
    spawn("controller", "controller", "--robot", "fr3", "--hub", hub)
    telemetry = Collector(lambda b: b)
    _tsub = zsession.declare_subscriber(RobotKeys.for_robot("fr3").telemetry, telemetry)
    # 4 s as this session sees them: the recorder, another session, starts receiving the new
    # emulator's states up to ~1 s later (0.05-0.6 s here when quiet; 1134 states recorded
    # of a 2 s wait once in a clean-clone run), and the file must hold > 1.5 s of them
    wait_for(
        lambda: len(monitor.snapshot()) >= 200 and len(telemetry.snapshot()) >= 50,
        90.0,
        "4 s of monitored states and 1 s of telemetry",
    )
    rec.signal(signal.SIGINT)
    assert rec.popen.wait(timeout=120) == 0, rec.output()[-2000:]
    schemas, msgs = _foxglove_messages(out)
    for topic, expected in EXPECTED_SCHEMAS.items():
        assert schemas.get(topic) == expected, topic
    # the raw states, as rabic replay reads them, against the transforms written for them:
    # each is stamped with its state's arrival time (the file's log time) and is one of the
    # monitored states (seq % 20 == 0), in order (a recorder running behind on a loaded
    # machine skips some; the rabic channels keep all)
    raw = {m.log_time_ns: decode_state(m.data, 7) for m in read_recording(out, raw=True) if m.kind == "state"}
    monitored = sum(1 for m in raw.values() if m.seq % MONITOR_DECIMATION == 0)
    transforms = msgs["/fr3/transforms"]
    assert len(raw) > 1500 and len(transforms) >= 10, (len(transforms), monitored)
    meta = fetch_meta(zsession, "fr3", 10.0)
    local = scene_for_meta(meta)
    links = [b.name for b in local.moving_bodies]
    seqs = []
    for t_ns, msg in transforms:
        st = raw[t_ns]
        assert st.seq % MONITOR_DECIMATION == 0
        seqs.append(st.seq)
        assert [tf.child_frame_id for tf in msg.transforms] == [f"fr3/{n}" for n in links]
        local.set_joints(np.asarray(st.state.q_rad), st.state.tick)  # the FR3 has no odometry
        pos, _quat = local.poses()
        got = np.array([[tf.translation.x, tf.translation.y, tf.translation.z] for tf in msg.transforms])
        np.testing.assert_allclose(got, pos, atol=POSE_TOL)
        assert msg.transforms[0].timestamp.seconds * 1_000_000_000 + msg.transforms[0].timestamp.nanos == t_ns
    assert seqs == sorted(seqs)
    assert len(msgs["/fr3/joint_states"]) >= len(transforms), "(no transforms while the model is built)"
    assert msgs["/fr3/scene"] and msgs["/fr3/health"] and msgs["/fr3/tracking"]
    # rabic replay reads the raw channels of the same file
    replayed = Collector(lambda b: decode_state(b, 7))
    _rsub = zsession.declare_subscriber(RobotKeys.for_robot("replayed").state, replayed)
    replay = spawn("replay", "replay", str(out), "--robot", "replayed", "--speed", "10", "--hub", hub)
    assert replay.popen.wait(timeout=120) == 0, replay.output()[-2000:]
    assert len(replayed.snapshot()) > 100, "rabic replay re-published the recorded states"
