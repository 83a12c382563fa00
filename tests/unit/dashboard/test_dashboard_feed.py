"""The feed's decoding and buffering, with stub subscribers (no network)."""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Any

import numpy as np
import pytest

from dashboard.config import DashboardConfig
from dashboard.feed import RobotFeed, telemetry_rows
from rabic_contract.clock import LatencySummary
from rabic_contract.codec import encode_health, encode_state, encode_telemetry
from rabic_contract.messages import HealthMsg, StateMsg, TelemetryMsg
from rabic_contract.robot import RobotMeta
from rabic_scenarios.factories import make_backend

DOF = 7


class _Payload:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Sample:
    def __init__(self, data: bytes) -> None:
        self.payload = _Payload(data)


class _Sub:
    def __init__(self, capacity: int) -> None:
        self.items: deque[_Sample] = deque(maxlen=capacity)
        self.undeclared = False

    def put(self, data: bytes) -> None:
        self.items.append(_Sample(data))

    def try_recv(self) -> _Sample | None:
        return self.items.popleft() if self.items else None

    def undeclare(self) -> None:
        self.undeclared = True


class _Session:
    def __init__(self) -> None:
        self.subs: dict[str, _Sub] = {}

    def declare_subscriber(self, key: str, handler: Any) -> Any:
        sub = _Sub(1 if key.endswith("/monitor") else 256)
        self.subs[key.rsplit("/", 1)[1]] = sub
        return sub


@pytest.fixture(scope="module")
def meta() -> RobotMeta:
    b = make_backend("fr3", "D", 1.766)
    m = b.meta
    b.close()
    return m


def _telemetry(t: float, rabic: bool = True) -> TelemetryMsg:
    rng = np.random.default_rng(int(t * 1000))
    kw: dict[str, Any] = {}
    if rabic:
        kw = dict(
            theta_r_rad=rng.normal(size=DOF),
            xi1=rng.normal(size=DOF),
            xi2=rng.normal(size=DOF),
            z=rng.normal(size=DOF),
            phi_hat=rng.normal(size=(DOF, 3)),
            psi_hat=rng.random(DOF),
        )
    return TelemetryMsg(
        controller_id="rabic@fr3",
        seq=1,
        t_send_ns=1,
        controller="rabic" if rabic else "pd",
        params_name="p",
        tick=int(t * 1000),
        time_s=t,
        theta_d_rad=rng.normal(size=DOF),
        e_rad=rng.normal(size=DOF) * 0.01,
        tau_Nm=rng.normal(size=DOF),
        **kw,
    )


def _state(t: float) -> bytes:
    b = make_backend("fr3", "D", 1.766)
    st = b.state().copy()
    b.close()
    st.time_s = t
    st.tick = int(t * 1000)
    st.tau_ext_Nm[:] = t
    st.contact_force_N = 2 * t
    return encode_state(StateMsg("fr3", st.tick, 1, st))


def _health(tick: int, cycles: int, misses: int) -> bytes:
    lat = LatencySummary(10, 1.0, 2.0, 3.0, 4.0, 5.0)
    msg = HealthMsg(
        "fr3", 1, 1, tick, cycles, misses, 0, {}, 0, 0, 1.0, 1.0, lat, lat, False, "", "move", "c"
    )
    return encode_health(msg)


def test_theta_d_error_is_rebuilt_from_rabic_telemetry() -> None:
    m = _telemetry(1.0)
    rows = telemetry_rows(m)
    q = np.asarray(m.theta_r_rad) - np.asarray(m.e_rad)  # RABIC: e = θr − q
    np.testing.assert_allclose(rows["e_d"], np.asarray(m.theta_d_rad) - q)
    np.testing.assert_allclose(rows["e_r"], m.e_rad)
    pd = _telemetry(1.0, rabic=False)
    np.testing.assert_allclose(telemetry_rows(pd)["e_d"], pd.e_rad)  # PD: θr = θd


def test_drain_decodes_everything_but_only_the_newest_state(meta: RobotMeta) -> None:
    session: Any = _Session()
    feed = RobotFeed(session, meta, DashboardConfig())
    for k in range(5):
        session.subs["telemetry"].put(encode_telemetry(_telemetry(0.02 * k)))
    session.subs["telemetry"].put(b"\x81\xa1v\x09")  # a map with the wrong version
    assert "state" not in session.subs  # the 1 kHz stream: the dashboard reads the 50 Hz copy
    for t in (0.1, 0.2, 0.3):
        session.subs["monitor"].put(_state(t))  # a one-slot ring keeps the last
    session.subs["health"].put(_health(100, 100, 0))
    session.subs["health"].put(_health(200, 200, 4))
    taken = feed.drain(now_ns=123)
    assert taken == 6 + 1 + 2
    assert len(feed.telemetry) == 5
    assert feed.adaptive is not None and feed.adaptive.widths["phi"] == DOF * 3
    assert feed.rejected.total == 1
    assert len(feed.state) == 1 and feed.latest_state is not None
    assert feed.latest_state.state.time_s == pytest.approx(0.3)
    assert feed.state.snapshot().channels["contact"][0, 0] == pytest.approx(0.6)
    assert feed.latest_health is not None and feed.latest_health.misses == 4
    assert feed.miss_window.rate() == pytest.approx(4 / 100)  # misses per cycle between the two
    assert feed.last_rx_ns == {"state": 123, "telemetry": 123, "health": 123}
    assert feed.drain() == 0
    feed.close()
    assert all(s.undeclared for s in session.subs.values())


def test_scenario_restart_clears_the_histories(meta: RobotMeta) -> None:
    session: Any = _Session()
    feed = RobotFeed(session, meta, DashboardConfig())
    for k in range(10):
        feed.add_telemetry(_telemetry(5.0 + 0.02 * k), 1)
    feed.add_telemetry(_telemetry(0.0), 2)
    assert len(feed.telemetry) == 1 and feed.restarts == 1


def test_wrong_dof_is_rejected(meta: RobotMeta) -> None:
    session: Any = _Session()
    feed = RobotFeed(
        session, dataclasses.replace(meta, joint_names=(*meta.joint_names, "x")), DashboardConfig()
    )
    session.subs["telemetry"].put(encode_telemetry(_telemetry(0.0)))
    feed.drain()
    assert feed.rejected["dof"] == 1
    assert len(feed.telemetry) == 0
