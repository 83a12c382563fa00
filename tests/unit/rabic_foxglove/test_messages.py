"""The Foxglove messages of rabic_foxglove.messages on a tiny model (no network)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("google.protobuf")

from rabic_contract.clock import LatencySummary
from rabic_contract.errors import ParameterError
from rabic_contract.messages import HealthMsg, TelemetryMsg
from rabic_contract.robot import RobotMeta, RobotState
from rabic_foxglove import messages as fm
from rabic_foxglove.layout import layout_json
from rabic_scenarios.scene_model import SceneModel
from tests.integration.foxglove_client import message_class

TINY = """
<mujoco><worldbody>
  <geom name="floor" type="plane" size="1 1 0.1"/>
  <geom name="crate" type="box" size="0.1 0.2 0.3" pos="1 0 0.3"/>
  <body name="b1" pos="0 0 0.5">
    <joint name="j1" type="hinge" axis="0 0 1"/>
    <geom type="capsule" size="0.05 0.2" pos="0.2 0 0" euler="0 90 0"/>
    <body name="b2" pos="0.4 0 0">
      <joint name="j2" type="hinge" axis="0 1 0"/>
      <geom type="cylinder" size="0.04 0.1"/>
      <geom type="sphere" size="0.03" pos="0 0 0.1"/>
    </body>
  </body>
</worldbody></mujoco>
"""
TOPICS = fm.RobotTopics.for_robot("tiny")


def _decoded(obj: Any) -> Any:
    """An SDK message as a protobuf message (the SDK's objects are write-only), through the
    schema it advertises."""
    schema = type(obj).get_schema()
    return message_class(schema.name, schema.data).FromString(obj.encode())


def _scene() -> SceneModel:
    model = mujoco.MjModel.from_xml_string(TINY)
    robot_geoms = tuple(g for g in range(model.ngeom) if model.geom_bodyid[g] > 0)
    return SceneModel(model, np.zeros(model.nq), ("j1", "j2"), robot_geoms)


def test_transforms_are_the_body_poses_of_q() -> None:
    scene = _scene()
    scene.set_joints(np.array([0.3, -0.7]))
    msg = _decoded(fm.frame_transforms(scene, TOPICS, 1_500_000_000))
    pos, quat = scene.poses()
    assert [t.child_frame_id for t in msg.transforms] == ["tiny/b1", "tiny/b2"]
    for t, p, q in zip(msg.transforms, pos, quat, strict=True):
        assert t.parent_frame_id == "tiny/world"
        assert (t.timestamp.seconds, t.timestamp.nanos) == (1, 500_000_000)
        np.testing.assert_allclose([t.translation.x, t.translation.y, t.translation.z], p)
        np.testing.assert_allclose([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z], q)


def test_scene_has_one_entity_per_body_with_its_primitives() -> None:
    update = _decoded(fm.scene_update(_scene(), TOPICS, 0))
    by_id = {e.id: e for e in update.entities}
    assert set(by_id) == {"tiny/world", "tiny/b1", "tiny/b2"}
    world = by_id["tiny/world"]
    assert world.frame_id == "tiny/world" and len(world.cubes) == 2  # the plane and the crate
    crate = max(world.cubes, key=lambda c: c.size.z)
    assert (crate.size.x, crate.size.y, crate.size.z) == pytest.approx((0.2, 0.4, 0.6))
    assert crate.pose.position.x == pytest.approx(1.0)
    assert by_id["tiny/b1"].frame_id == "tiny/b1" and len(by_id["tiny/b1"].triangles) == 1  # capsule
    b2 = by_id["tiny/b2"]
    assert len(b2.cylinders) == 1 and len(b2.spheres) == 1
    assert b2.spheres[0].size.x == pytest.approx(0.06)


def _schema_fields(name: str) -> set[str]:
    return set(json.loads(fm.JSON_SCHEMAS[name])["properties"])


def test_typed_messages_match_their_schemas() -> None:
    meta = RobotMeta(
        "tiny", "tiny", ("j1", "j2"), (1.0, 1.0), (1.0, 1.0), (-1.0, -1.0), (1.0, 1.0), (1.0, 1.0)
    )
    st = RobotState(dof=2, tick=3, time_s=0.003, tau_ext_Nm=np.array([np.inf, 1.0]))
    torques = fm.torques(st, 3_000_000)
    assert set(torques) == _schema_fields("rabic.JointTorques")
    assert torques["tau_ext_Nm"] == [0.0, 1.0], "non-finite values become 0 (JSON has no inf)"
    json.dumps(torques, allow_nan=False)
    tel = TelemetryMsg(
        "c", 1, 0, "rabic", "D", 3, 0.003, theta_d_rad=np.array([1.0, 2.0]), e_rad=np.array([0.1, 0.2]),
        tau_Nm=np.zeros(2), theta_r_rad=np.array([0.9, 2.1]), phi_hat=np.arange(6.0).reshape(2, 3),
        psi_hat=np.array([5.0, 6.0]),
    )  # fmt: skip
    tr = fm.tracking(tel, 3_000_000)
    assert set(tr) == _schema_fields("rabic.Tracking")
    assert tr["e_d_rad"] == pytest.approx([0.2, 0.1]), "θd − θ = θd − θr + e"
    ad = fm.adaptive(meta.joint_names, tel.phi_hat, tel.psi_hat, 3, 0.003, 3_000_000)
    assert set(ad) == _schema_fields("rabic.Adaptive")
    assert ad["phi_hat"][1] == {"joint": "j2", "terms": [3.0, 4.0, 5.0]}
    h = HealthMsg(
        "tiny", 1, 0, 100, 100, 4, 1, {"lease": 2}, 0, 3, 0.99, 0.9,
        LatencySummary(10, 1.0, 2.0, 3.0, 4.0, 5.0), LatencySummary(), False, "", "move", "c",
    )  # fmt: skip
    hm = fm.health(h, 100_000_000)
    recent = {"success_rate_min_recent", "consecutive_misses_max_recent"}
    assert set(hm) == _schema_fields("rabic.Health") - recent, "a robot that does not send them"
    assert hm["miss_rate"] == pytest.approx(0.04) and hm["rejected_total"] == 2
    hm = fm.health(dataclasses.replace(h, success_rate_min_recent=0.95, consecutive_misses_max_recent=2), 0)
    assert set(hm) == _schema_fields("rabic.Health")
    assert (hm["success_rate_min_recent"], hm["consecutive_misses_max_recent"]) == (0.95, 2)
    js = _decoded(fm.joint_states(meta, st, 3_000_000))
    assert [j.name for j in js.joints] == ["j1", "j2"]


def test_topics_validate_the_robot_id() -> None:
    assert TOPICS.transforms == "/tiny/transforms" and TOPICS.frame("b1") == "tiny/b1"
    with pytest.raises(ParameterError):
        fm.RobotTopics.for_robot("a/b")


def test_the_layout_file_is_up_to_date() -> None:
    path = Path(__file__).resolve().parents[3] / "docs" / "foxglove-layout.json"
    assert path.read_text() == layout_json(), (
        "regenerate: python -m rabic_foxglove.layout docs/foxglove-layout.json"
    )
    topics = json.dumps(json.loads(path.read_text()))
    for t in ("/fr3/scene", "/fr3/tracking.e_r_rad[0]", "/fr3/adaptive.psi_hat[0]", "/fr3/health.rtt_p99_us"):
        assert t in topics
