"""A controller that fell behind answers the newest of the states queued up, as libfranka's
``receiveRobotState`` does, not each of them in order (each too late for its robot).

A real ControllerNode on a real Zenoh session, its state callback fed directly (a sample
with the robot's payload) so that "queued behind a slow step" and the states' ages are
exact: the queued states come back to back, the commands are read from the session.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace

import pytest
import zenoh

from controller_service import node as node_mod
from controller_service.node import ControllerNode, ControllerNodeConfig
from rabic_contract.codec import decode_command, encode_state
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import StateMsg
from rabic_scenarios.catalog import scenario_for
from rabic_scenarios.factories import build_controllers
from tests.integration.conftest import Collector, wait_for
from tests.unit.rabic_contract.contract_samples import sample_meta, sample_state

pytestmark = pytest.mark.integration

MS = 1_000_000


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    payload: _Payload


@pytest.fixture
def node(zsession: zenoh.Session, request: pytest.FixtureRequest) -> Iterator[ControllerNode]:
    skip = getattr(request, "param", True)
    meta = sample_meta()
    # stale_after_ms: the pauses below must not make the robot stale (a restart, not a skip)
    cfg = ControllerNodeConfig("fr3", "test@fr3", stale_after_ms=10_000.0, skip_superseded=skip)
    n = ControllerNode(zsession, cfg)
    n.meta = meta
    scenario = scenario_for("fr3", None)
    n.use(build_controllers("fr3", scenario.trajectory(), meta.period_s, None, "rabic"), "rabic")
    runner = threading.Thread(target=n.run, name="node", daemon=True)
    runner.start()
    wait_for(lambda: n._cmd_pub is not None, 10.0, "the node's publishers")
    yield n
    n.stop()
    runner.join(timeout=10.0)
    assert not runner.is_alive()


def _state(seq: int, age_ns: int) -> _Sample:
    st = replace(sample_state(), tick=seq, time_s=1.0 + seq * 1e-3, mode="move", reflex=False)
    msg = StateMsg("fr3", seq, time.monotonic_ns() - age_ns, st)
    return _Sample(_Payload(encode_state(msg)))


def _feed(n: ControllerNode, commands: Collector, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Three states in time, then a backlog (ages 5, 4, 3, 2 ms, then 0.2 ms) back to back,
    then, after a pause, one 3 ms old; returns the states answered."""
    # "back to back" generous for a loaded CI machine; the pause below is well over it
    monkeypatch.setattr(node_mod, "BACK_TO_BACK_PERIODS", 30.0)  # 30 ms
    for seq in range(3):
        if seq:
            time.sleep(0.1)  # the stimulus: states a period apart or more, never queued
        n._on_state(_state(seq, 50_000))
    for seq, age_ms in zip(range(3, 8), (5.0, 4.0, 3.0, 2.0, 0.2), strict=True):
        n._on_state(_state(seq, int(age_ms * MS)))
    time.sleep(0.1)  # the stimulus: a pause, so the next state is one the callback waited for
    n._on_state(_state(8, 3 * MS))  # the newest there is: answered however old
    # every command was put before the last _on_state returned, in order: the one for
    # state 8 comes last
    wait_for(lambda: any(c.state_seq == 8 for c in commands.snapshot()), 5.0, "the command for state 8")
    return [c.state_seq for c in commands.snapshot()]


def _answered(n: ControllerNode, zsession: zenoh.Session, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """:func:`_feed`, with the commands read from the session."""
    commands = Collector(lambda b: decode_command(b, 7))
    sub = zsession.declare_subscriber(RobotKeys.for_robot("fr3").command, commands)
    try:
        return _feed(n, commands, monkeypatch)
    finally:
        sub.undeclare()


def test_a_backlog_is_answered_at_its_newest_state(
    node: ControllerNode, zsession: zenoh.Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    answered = _answered(node, zsession, monkeypatch)
    assert answered == [0, 1, 2, 7, 8], answered  # 3-6 were a period old and queued: skipped
    assert node.superseded == 4
    assert node.states == 5


@pytest.mark.parametrize("node", [False], indirect=True)
def test_answer_every_state_answers_the_backlog_in_order(
    node: ControllerNode, zsession: zenoh.Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    answered = _answered(node, zsession, monkeypatch)
    assert answered == list(range(9)), answered
    assert node.superseded == 0
