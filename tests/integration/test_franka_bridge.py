"""The FR3 bridge (`rabic bridge franka`) against franky-sim, a libfranka-protocol simulator.

Real processes: franky-sim (``python -m franka_bridge.sim``), the bridge, the controller,
and this process as a Zenoh client. franky-sim binds TCP 1337/1338 of one address (libfranka
has no port option), so each test's simulator takes its own random free 127.x.y.z address
(``--hostname auto``) and its own Zenoh hub port: tests do not collide. Every process is
stopped at teardown (the bridge before the simulator), every wait has a timeout.

franky-sim runs its 1 kHz loop in Python and falls behind real time on a loaded machine;
everything here is timed on the robot's clock (``time_s``) or on events, not on wall time.
"""

from __future__ import annotations

import logging
import math
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from controller_service.params import RabicParams, load_shipped
from controller_service.trajectories import paper_fr3_trajectory
from franka_bridge.bridge import FrankaBridge
from franka_bridge.config import BridgeConfig
from franka_bridge.franka_backend import RobotFault, fr3_meta
from franka_bridge.record import ACTION_CODES, OUTCOME_HIT, OUTCOME_MISS, PHASE_CODES
from franka_bridge.sim import SCENARIO_D_Q0_rad, random_loopback_addresses
from franka_bridge.supervisor import Action, Phase
from rabic_contract.client import control_request, fetch_meta
from rabic_contract.codec import CommandEncoder, decode_health, decode_state, decode_telemetry
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import REFLEX_COMMUNICATION, HealthMsg, StateMsg
from rabic_contract.robot import RobotState
from rabic_contract.zenoh_config import ZenohOptions, open_session
from robot_runtime.endpoint import RobotEndpoint
from robot_runtime.lease import CommandLease
from tests.integration.conftest import Collector, Proc, wait_for

pylibfranka = pytest.importorskip("pylibfranka", reason="the bridge needs pylibfranka (test extra)")
pytest.importorskip("franky_sim", reason="these tests need franky-sim (test extra)")

pytestmark = pytest.mark.integration

ROBOT = "fr3"
KEYS = RobotKeys.for_robot(ROBOT)
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
STEP_MAX_Nm = 1000.0 * 0.001  # 1000 Nm/s over one 1 ms cycle
D = np.array([10.0, 10.0, 10.0, 10.0, 4.0, 4.0, 2.0])  # the bridge's default damping
WRITES = (ACTION_CODES[Action.START], ACTION_CODES[Action.SEND], ACTION_CODES[Action.FINISH])
# franky-sim's MuJoCo FR3 uses the published Coulomb friction (frictionloss), which it does
# not compensate (a real FR3 adds its own friction compensation).
FRICTION_Nm = np.array([1.137, 1.137, 1.137, 1.137, 0.763, 0.44, 0.248])


@dataclass
class FrankySim:
    """A running franky-sim and the address the bridge connects to."""

    ip: str
    proc: Proc


@pytest.fixture
def franky_sim(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[FrankySim]:
    """franky-sim at Scenario D's θd(0) on a free loopback address; stopped at teardown.

    Indirect parameter: the simulator's speed (fraction of real time, default 1).
    """
    speed = float(getattr(request, "param", 1.0))
    argv = [sys.executable, "-m", "franka_bridge.sim", "--hostname", "auto", "--speed", str(speed)]
    proc = Proc("franky-sim", argv, tmp_path / "franky-sim.log")
    try:
        proc.start()
        proc.wait_output("franky-sim ready at", 120)
        m = re.search(r"franky-sim ready at (\S+)", proc.output())
        assert m is not None
        yield FrankySim(m.group(1), proc)
    finally:
        proc.stop(timeout_s=20)


def start_bridge(spawn: Callable[..., Proc], sim: FrankySim, hub: str, record: Path, *extra: str) -> Proc:
    """`rabic bridge franka` on ``sim``, recording every cycle; waits until it serves."""
    bridge = spawn(
        "bridge",
        "bridge", "franka", "--robot-ip", sim.ip, "--scene", "franky-sim", "--hub", hub,
        "--record", str(record), "--record-cycles", "60000", *extra,
    )  # fmt: skip
    bridge.wait_output("bridge ready", 90)
    return bridge


def start_controller(spawn: Callable[..., Proc], hub: str) -> Proc:
    """The unchanged controller service: RABIC, the paper's FR3 gains, Scenario D."""
    return spawn(
        "controller",
        "controller", "--robot", ROBOT, "--controller", "rabic", "--scenario", "D",
        "--scenario-start", "--hub", hub, "--meta-timeout", "90",
    )  # fmt: skip


def stop_bridge(bridge: Proc, record: Path, sig: int | None = signal.SIGTERM) -> dict[str, np.ndarray]:
    """Signal the bridge (None: it was already), wait for its clean exit, load its record."""
    if sig is not None:
        bridge.signal(sig)
    assert bridge.popen.wait(timeout=60) == 0, bridge.output()
    with np.load(record) as data:
        return {k: data[k] for k in data.files}


def subscribe(session: zenoh.Session) -> tuple[Collector, Collector, list[Any]]:
    states = Collector(lambda b: decode_state(b, 7))
    health = Collector(decode_health)
    subs = [session.declare_subscriber(KEYS.state, states), session.declare_subscriber(KEYS.health, health)]
    return states, health, subs


def last_health(
    health: Collector, pred: Callable[[HealthMsg], bool], timeout_s: float, what: str
) -> HealthMsg:
    return wait_for(lambda: next((h for h in reversed(health.snapshot()) if pred(h)), None), timeout_s, what)


def robot_ok(replies: list[Any], verb: str) -> None:
    robot = [r for r in replies if r.responder_id == ROBOT]
    assert robot and robot[0].ok, f"{verb}: {replies}"


def theta_d(t_s: np.ndarray) -> np.ndarray:
    return paper_fr3_trajectory().positions(t_s)


def stick_error_rad() -> np.ndarray:
    """e* = F_c / K_P per joint: the error at which RABIC's torque reaches Coulomb friction.

    RABIC with l ≈ 1 (the paper's 0.999) is, for slow motion, v ≈ (1 + k1 k2) ξ1 +
    (k1 + k2)(ė + μ e) + τ̂ + ψ̂ sgn z: a static error e gives at once the torque K_P e with
    K_P = μ (k1 + k2) + 1 + k1 k2; the integral and adaptive terms (μ∫e in ξ1, φ̂, ψ̂) only
    grow in the direction that reduces a persisting error. The Scenario D sweep needs almost
    no torque besides friction (θ̈d ≤ 0.07 rad/s², θ̇d ≤ 0.22 rad/s: inertia and viscous terms
    < 0.1 Nm), and franky-sim compensates gravity exactly but not the Coulomb friction F_c
    (its MuJoCo model has the published frictionloss), so a joint sticks until K_P |e|
    reaches F_c.
    """
    p = load_shipped("paper_fr3_rabic")
    assert isinstance(p, RabicParams)
    k1, k2, mu = (np.asarray(v, dtype=np.float64) for v in (p.k1, p.k2, p.mu))
    return FRICTION_Nm / (mu * (k1 + k2) + 1.0 + k1 * k2)


def tracking_bound_rad(t_s: np.ndarray, fresh: np.ndarray) -> tuple[np.ndarray, float]:
    """The bound on |θd − q| over a run at robot times ``t_s`` with a fresh command at the
    rows ``fresh``; returns (bound per joint [rad], the longest hold [s]).

    Stuck, a joint lags by at most e* (:func:`stick_error_rad`); after breaking away it
    overshoots zero error by at most the stuck error again (the undamped case): 2 e*. While
    the robot runs on a held torque - misses, or robot cycles the bridge did not read - the
    loop is open: the lag grows by at most the distance the desired motion covers, θ̇d,max
    times the longest hold T (counted for every joint, since joint 1's slips drive the
    others through the arm's inertia), and is again at most doubled by the overshoot. With
    tau_ext = 0 the reference model keeps θr = θd; a controller restart (aligned reference)
    starts from an error already within the bound and relaxes without overshoot.
    """
    hold_s = float(np.diff(t_s[fresh]).max()) if fresh.size > 1 else float(t_s[-1] - t_s[0])
    ev = paper_fr3_trajectory().evaluator()
    speed = 0.0
    for t in t_s[:: max(1, t_s.size // 2000)]:
        ev.evaluate(float(t))
        speed = max(speed, float(np.abs(ev.dq).max()))
    return 2.0 * (stick_error_rad() + speed * hold_s), hold_s


# --------------------------------------------------------------------------------------------
class TestDriver:
    """This process as a controller: answers every state, with good and bad commands."""

    __test__ = False

    def __init__(self, session: zenoh.Session, cid: str) -> None:
        self.enc = CommandEncoder(cid, 7)
        self.enc6 = CommandEncoder(cid, 6)
        self.other = CommandEncoder("intruder", 7)
        self.pub = session.declare_publisher(KEYS.command, express=True)
        self.answered = 0
        self.bad = dict.fromkeys(("malformed", "dof", "non_finite", "range", "lease", "future"), 0)
        self.active = True
        self.lock = threading.Lock()
        self.seq = 0
        self.stop_at: int | None = None

    def finish(self, n_zero: int) -> None:
        """Answer the next ``n_zero`` states with zero torque and nothing bad, then no more
        (the robot holds the last command through the misses that follow: zero, not 12 Nm)."""
        with self.lock:
            self.stop_at = self.answered + n_zero

    def torque(self, n: int) -> np.ndarray:
        tau = np.zeros(7)
        if n < 300:
            tau[0], tau[6] = 0.3, 0.05  # small and smooth
        else:
            tau[6] = 5000.0 if (n // 60) % 2 == 0 else -5000.0  # legal on the wire, absurd for a joint
        return tau

    def __call__(self, sample: zenoh.Sample) -> None:
        try:
            msg: StateMsg = decode_state(sample.payload.to_bytes(), 7)
        except Exception:
            return
        with self.lock:  # active is read under the lock: after stop() nothing more is sent
            if not self.active:
                return
            n, s = self.answered, msg.seq
            if self.stop_at is not None:
                if n >= self.stop_at:
                    self.active = False
                    return
                tau = np.zeros(7)
            else:
                if n % 25 == 0:
                    self._bad(s)
                tau = self.torque(n)
            self.pub.put(self.enc.encode(tau, s, self.seq))
            self.seq += 1
            self.answered = n + 1

    def _bad(self, s: int) -> None:
        put, b = self.pub.put, self.bad
        put(b"\x92\x01\x02garbage")
        b["malformed"] += 1
        put(self.enc6.encode(np.zeros(6), s, self.seq))
        b["dof"] += 1
        put(self.enc.encode(np.array([math.nan, 0, 0, 0, 0, 0, 0]), s, self.seq))
        put(self.enc.encode(np.array([0, 0, 0, 0, 0, 0, math.inf]), s, self.seq))
        b["non_finite"] += 2
        put(self.enc.encode(np.array([2e4, 0, 0, 0, 0, 0, 0]), s, self.seq))
        b["range"] += 1
        put(self.other.encode(np.full(7, 50.0), s, self.seq))
        b["lease"] += 1
        put(self.enc.encode(np.full(7, 50.0), s + 1000, self.seq))
        b["future"] += 1


def test_state_is_what_libfranka_reads_and_bad_commands_never_reach_it(
    franky_sim: FrankySim, spawn: Callable[..., Proc], hub: str, zsession: zenoh.Session, tmp_path: Path
) -> None:
    record = tmp_path / "record.npz"
    bridge = start_bridge(
        spawn, franky_sim, hub, record, "--tau-ext", "robot", "--deadline-us", "900", "--miss-limit", "100000"
    )
    meta = fetch_meta(zsession, ROBOT, 30)
    assert (meta.model, meta.scene, meta.dof, meta.gravity_compensated) == ("fr3", "franky-sim", 7, True)
    np.testing.assert_array_equal(meta.tau_max_Nm, TAU_MAX)
    states, health, subs = subscribe(zsession)
    wait_for(lambda: len(states.snapshot()) > 100, 30, "idle states")
    assert {m.state.mode for m in states.snapshot()} == {"idle"}

    driver = TestDriver(zsession, "test-ctl")
    subs.append(zsession.declare_subscriber(KEYS.state, driver))
    robot_ok(control_request(zsession, ROBOT, "test-ctl", "claim"), "claim")
    wait_for(lambda: driver.answered >= 900, 120, "900 states answered")
    # No command of the holder may arrive after its release (it would count as "lease"): it
    # ends on zero torque, then the robot runs 20 cycles with no command (none in flight).
    driver.finish(50)
    wait_for(lambda: not driver.active, 30, "the driver's last zero torques")
    seq_done = health.snapshot()[-1].seq
    last_health(health, lambda h: h.seq > seq_done and h.consecutive_misses >= 20, 10, "20 idle cycles")
    robot_ok(control_request(zsession, ROBOT, "test-ctl", "release"), "release")
    bridge.wait_output("safe stop (released) done", 60)
    h = last_health(health, lambda h: all(h.rejected.get(r, 0) for r in driver.bad), 10, "rejections")
    for sub in subs:
        sub.undeclare()
    rows = stop_bridge(bridge, record)
    out = bridge.output()

    # 1. The published state is libfranka's state, field by field, bit for bit.
    index = {int(s): i for i, s in enumerate(rows["seq"])}
    msgs = [m for m in states.snapshot() if m.seq in index]
    assert len(msgs) > 500, len(msgs)
    t0 = rows["robot_time_s"][0]
    modes = set()
    for m in msgs:
        i, st = index[m.seq], m.state
        np.testing.assert_array_equal(st.q_rad, rows["q"][i])
        np.testing.assert_array_equal(st.dq_rad_per_s, rows["dq"][i])
        np.testing.assert_array_equal(st.tau_measured_Nm, rows["tau_J"][i])
        np.testing.assert_array_equal(st.tau_ext_Nm, rows["tau_ext_hat_filtered"][i])
        np.testing.assert_array_equal(st.pose_ee, rows["O_T_EE"][i])
        want_cmd = rows["tau_J_d"][i] if rows["in_motion"][i] else np.zeros(7)
        np.testing.assert_array_equal(st.tau_cmd_Nm, want_cmd)
        assert st.contact_force_N == pytest.approx(
            float(np.linalg.norm(rows["O_F_ext_hat_K"][i][:3])), abs=1e-12
        )
        assert st.success_rate == rows["control_command_success_rate"][i]
        assert st.time_s == pytest.approx(rows["robot_time_s"][i] - t0, abs=1e-9)
        assert st.tick == round(st.time_s * 1000)
        modes.add(st.mode)
    assert modes <= {"idle", "move"} and "move" in modes
    # franky-sim 1.0.4 copies tau_J (gravity included) into tau_ext_hat_filtered: the bridge says so
    assert "tau_ext_hat_filtered equals tau_J" in out

    # 2. Every bad command was rejected and counted by reason; none was applied.
    for reason, n_sent in driver.bad.items():
        assert 1 <= h.rejected.get(reason, 0) <= n_sent, (reason, h.rejected)
    assert "torques guarded 0" in out  # nothing non-finite ever got past the decoder

    # 3. What was written to libfranka: finite, within 87 / 12 Nm, at most 1000 Nm/s.
    writes = np.isin(rows["action"], WRITES)
    sent = rows["sent"][writes]
    assert np.isfinite(sent).all()
    assert (np.abs(sent) <= TAU_MAX).all()
    starts = np.flatnonzero(rows["action"][writes] == ACTION_CODES[Action.START])
    assert starts.size == 1
    assert (np.abs(sent[starts[0]]) <= STEP_MAX_Nm + 1e-12).all()  # a motion starts from zero
    assert (np.abs(np.diff(sent[starts[0] :], axis=0)) <= STEP_MAX_Nm + 1e-9).all()
    assert np.abs(rows["cmd"][:, 6]).max() == 5000.0
    assert sent[:, 6].max() == 12.0 and sent[:, 6].min() == -12.0  # saturated, reached by ramping
    # ... and what franky-sim received (its tau_J_d) is only ever one of those torques (the
    # state carries it as float32 on the wire)
    received = rows["tau_J_d"][rows["in_motion"]].astype(np.float32)
    written = {tuple(row) for row in sent.astype(np.float32)} | {(0.0,) * 7}
    assert all(tuple(row) in written for row in received)

    # 4. The motion ended cleanly: pylibfranka, connecting directly, finds the robot idle where
    # the bridge last saw it.
    robot = pylibfranka.Robot(franky_sim.ip, pylibfranka.RealtimeConfig.kIgnore)
    direct = robot.read_once()
    assert direct.robot_mode == pylibfranka.RobotMode.Idle
    # (joint 7, light and last driven at its 12 Nm limit, coasts a little between the bridge's
    # last state and franky-sim holding it: 2.0 mrad seen on a loaded machine)
    np.testing.assert_allclose(direct.q, rows["q"][-1], atol=5e-3)
    np.testing.assert_allclose(direct.O_T_EE, rows["O_T_EE"][-1], atol=5e-3)
    del robot


# --------------------------------------------------------------------------------------------
SIM_SPEED = 0.5
"""franky-sim steps in Python; at full speed it takes a whole core of this 2-core machine and
starves the controller (round trips past the deadline). At half speed its clock still
advances 1 ms per state and the deadline is still 900 µs after each state."""
MISS_LIMIT = 300  # tolerates this machine's scheduling stalls; a real FR3 run keeps the default 20
TRACK_S = 8.0
RESUME_S = 4.0


def state_time(states: Collector) -> float:
    last = states.last()
    return float(last.state.time_s) if last is not None else -1.0


@pytest.mark.slow
@pytest.mark.parametrize("franky_sim", [SIM_SPEED], indirect=True)
def test_rabic_tracks_scenario_d_then_holds_damps_stops_and_resumes_without_a_jump(
    franky_sim: FrankySim, spawn: Callable[..., Proc], hub: str, zsession: zenoh.Session, tmp_path: Path
) -> None:
    record = tmp_path / "record.npz"
    bridge = start_bridge(
        spawn, franky_sim, hub, record,
        "--tau-ext", "zero", "--deadline-us", "900", "--miss-limit", str(MISS_LIMIT),
    )  # fmt: skip
    states, health, subs = subscribe(zsession)
    ctl = start_controller(spawn, hub)
    bridge.wait_output("torque control started", 90)
    wait_for(lambda: states.last() is not None, 10, "states")
    t_start = state_time(states)
    wait_for(lambda: state_time(states) >= t_start + TRACK_S, 120, f"{TRACK_S} s of tracking")

    ctl.signal(signal.SIGKILL)  # the controller goes away without releasing anything
    h = last_health(health, lambda h: h.reflex_reason == REFLEX_COMMUNICATION, 60, "the reflex")
    assert h.mode == "reflex" and h.consecutive_misses_max >= MISS_LIMIT
    bridge.wait_output(f"safe stop ({REFLEX_COMMUNICATION}) done", 60)
    last_health(health, lambda h: h.lease_holder == "", 30, "the lease to lapse")

    ctl2 = start_controller(spawn, hub)
    ctl2.wait_output("controller 'rabic@fr3'", 90)
    wait_for(lambda: states.last().state.mode == "reflex", 5, "reflex held until recover")
    robot_ok(control_request(zsession, ROBOT, "test", "recover"), "recover")
    wait_for(lambda: bridge.output().count("torque control started") == 2, 60, "the motion to resume")
    t_resume = state_time(states)
    wait_for(lambda: state_time(states) >= t_resume + RESUME_S, 120, f"{RESUME_S} s after resuming")
    bridge.signal(signal.SIGINT)  # Ctrl-C while the controller drives: damped, finished, exit 0
    bridge.wait_output("safe stop (shutdown) done", 60)
    for sub in subs:
        sub.undeclare()
    rows = stop_bridge(bridge, record, sig=None)
    direct = pylibfranka.Robot(franky_sim.ip, pylibfranka.RealtimeConfig.kIgnore).read_once()
    assert direct.robot_mode == pylibfranka.RobotMode.Idle  # the motion was finished, not cut

    t = rows["robot_time_s"] - rows["robot_time_s"][0]
    phase, action, outcome = rows["phase"], rows["action"], rows["outcome"]
    starts = np.flatnonzero(action == ACTION_CODES[Action.START])
    finishes = np.flatnonzero(action == ACTION_CODES[Action.FINISH])
    assert starts.size == 2 and finishes.size == 2, (starts, finishes)

    # 1. Tracking: from the first start to the kill, within the derived bound on every joint.
    hits = np.flatnonzero(outcome == OUTCOME_HIT)
    last_hit = int(hits[hits < finishes[0]][-1])
    run1 = np.arange(starts[0], last_hit + 1)
    np.testing.assert_allclose(rows["q"][starts[0]], SCENARIO_D_Q0_rad, atol=1e-3)  # started at θd(0)
    err = np.abs(theta_d(t[run1]) - rows["q"][run1])
    fresh1 = np.flatnonzero(outcome[run1] == OUTCOME_HIT)
    bound, hold_s = tracking_bound_rad(t[run1], fresh1)
    assert t[last_hit] - t[starts[0]] >= TRACK_S - 0.5
    assert (err.max(axis=0) <= bound).all(), f"max |θd − q| {err.max(axis=0)} > {bound} (hold {hold_s} s)"
    assert np.abs(rows["q"][run1, 0]).max() > 0.2  # joint 1 really swept

    # 2. Killed: the last torque is held for MISS_LIMIT − 1 cycles, then damping, then finished.
    hold = np.arange(last_hit + 1, last_hit + MISS_LIMIT)
    assert (outcome[hold] == OUTCOME_MISS).all()
    np.testing.assert_array_equal(rows["sent"][hold], np.broadcast_to(rows["sent"][last_hit], (hold.size, 7)))
    damp = np.arange(last_hit + MISS_LIMIT, finishes[0] + 1)
    assert (phase[damp[:-1]] == PHASE_CODES[Phase.STOPPING]).all()
    assert phase[finishes[0]] == PHASE_CODES[Phase.HALTED]
    prev = rows["sent"][damp[0] - 1]
    for k in damp:  # tau = -D dq, through the 87/12 Nm and 1 Nm-per-cycle limits
        lo = np.maximum(prev - STEP_MAX_Nm, -TAU_MAX)
        hi = np.minimum(prev + STEP_MAX_Nm, TAU_MAX)
        prev = np.minimum(np.maximum(-D * rows["dq"][k], lo), hi)
        np.testing.assert_allclose(rows["sent"][k], prev, rtol=0, atol=1e-12)
    dq_end = np.abs(rows["dq"][finishes[0]]).max()
    assert dq_end < 0.02 or t[finishes[0]] - t[damp[0]] <= 1.0 + 0.01  # still, or the damp time
    between = np.arange(finishes[0] + 1, starts[1])  # halted until recover, then idle until a command
    assert (action[between] == ACTION_CODES[Action.READ]).all()
    n_halted = int((phase[between] == PHASE_CODES[Phase.HALTED]).sum())
    assert n_halted > 100 and (phase[between[n_halted:]] == PHASE_CODES[Phase.IDLE]).all()
    assert (rows["robot_mode"][between[5:]] == int(pylibfranka.RobotMode.Idle)).all()  # motion over

    # 3. Resumed without a torque jump: the restarted controller begins at the robot's state, and
    # every command's rate limit runs from the torque the robot applies (its tau_J_d: zero when
    # a motion starts, the held torque after missed cycles), so no answer needs clipping (the
    # bridge's rate limiter had nothing to do), in either motion ...
    for run in (run1, np.arange(starts[1], finishes[1])):
        answered = run[(outcome[run] == OUTCOME_HIT) | (run == run[0])]
        assert answered.size > 100
        np.testing.assert_array_equal(rows["sent"][answered], rows["cmd"][answered])
    assert (np.abs(rows["cmd"][starts[1]]) <= STEP_MAX_Nm).all()
    # ... the measured joint torque (gravity included) moves by no more than the controller's
    # own start ramp (1 Nm per cycle from zero: resumed at rest on a moving reference, the law
    # asks for up to ~3 Nm at once) plus what it moves while tracking ...
    dtau = np.abs(np.diff(rows["tau_J"], axis=0))
    around = np.arange(starts[1] - 20, starts[1] + 300)
    bound_dtau = STEP_MAX_Nm + 2.0 * dtau[run1[1000:]].max()
    assert dtau[around].max() <= bound_dtau, (dtau[around].max(axis=0), bound_dtau)
    assert phase[finishes[1]] == PHASE_CODES[Phase.DONE]  # the Ctrl-C stop
    # ... and it tracks again: joint 1 gets back within the bound.
    run2 = np.arange(starts[1], finishes[1])
    late = run2[t[run2] >= t[starts[1]] + RESUME_S - 1.0]
    err2 = np.abs(theta_d(t[late]) - rows["q"][late])
    bound2, hold2_s = tracking_bound_rad(t[late], np.flatnonzero(outcome[late] == OUTCOME_HIT))
    assert (err2.max(axis=0) <= bound2).all(), f"after resuming: {err2.max(axis=0)} > {bound2} ({hold2_s} s)"


# --------------------------------------------------------------------------------------------
def test_a_lost_robot_is_reported_and_recover_reconnects(
    franky_sim: FrankySim, spawn: Callable[..., Proc], hub: str, zsession: zenoh.Session, tmp_path: Path
) -> None:
    bridge = start_bridge(spawn, franky_sim, hub, tmp_path / "record.npz", "--tau-ext", "zero")
    states, health, subs = subscribe(zsession)
    wait_for(lambda: len(states.snapshot()) > 50, 30, "states")
    franky_sim.proc.signal(signal.SIGSTOP)  # the robot falls silent (cable pulled)
    try:
        h = last_health(health, lambda h: h.reflex_reason == "connection_lost", 30, "the loss in health")
        assert h.reflex and h.mode == "reflex"
        bridge.wait_output("Last states:", 5)
        assert "UDP receive: Timeout" in bridge.output()
    finally:
        franky_sim.proc.signal(signal.SIGCONT)
    seq_lost = states.last().seq
    time.sleep(0.5)
    robot_ok(control_request(zsession, ROBOT, "test", "recover"), "recover")
    bridge.wait_output("reconnected to the robot", 30)
    wait_for(lambda: states.last().seq > seq_lost + 50, 30, "states again")
    new = [m for m in states.snapshot() if m.seq > seq_lost]
    assert {m.state.mode for m in new[-20:]} == {"idle"}
    last_health(health, lambda h: not h.reflex, 10, "the reflex cleared")
    for sub in subs:
        sub.undeclare()
    stop_bridge(bridge, tmp_path / "record.npz")


# --------------------------------------------------------------------------------------------
class ScriptedRobot:
    """The robot side of the loop, scripted: paced at 1 kHz like libfranka, and raising a
    libfranka reflex on request - franky-sim never produces one. Everything else in this
    test is real (the bridge loop, its endpoint, Zenoh, the control verbs)."""

    def __init__(self) -> None:
        self.meta = fr3_meta(ROBOT, "scripted")
        self.state = RobotState(dof=7)
        self.state.q_rad[:] = SCENARIO_D_Q0_rad
        self.raw = None
        self.robot_mode = "idle"
        self.robot_time_s = 0.0
        self.robot_dt_s = 0.001
        self.motion = False
        self.starts = 0
        self.recovers = 0
        self.fail_at_s: float | None = None
        self._next_ns = time.monotonic_ns()

    @property
    def in_motion(self) -> bool:
        return self.motion

    def read(self) -> RobotState:
        self._next_ns += 1_000_000
        delay = self._next_ns - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay * 1e-9)
        self.robot_time_s += 0.001
        if self.motion and self.fail_at_s is not None and self.robot_time_s >= self.fail_at_s:
            self.motion, self.robot_mode, self.fail_at_s = False, "reflex", None
            raise RobotFault("joint_velocity_violation", "libfranka: motion aborted by reflex!")
        return self.state

    def start(self) -> None:
        if self.robot_mode == "reflex":
            raise RobotFault("reflex", "libfranka: cannot start a motion in reflex mode")
        self.motion = True
        self.starts += 1

    def write(self, tau_Nm: np.ndarray, *, finish: bool = False) -> None:
        self.state.tau_cmd_Nm[:] = tau_Nm
        if finish:
            self.motion = False

    def abort(self) -> None:
        self.motion = False

    def recover(self) -> None:
        self.recovers += 1
        self.robot_mode = "idle"

    def connect(self) -> None:
        pass

    def errors(self) -> str:
        return "joint_velocity_violation" if self.robot_mode == "reflex" else ""


def test_a_libfranka_reflex_is_reported_and_recovered_only_when_asked(
    hub: str, zsession: zenoh.Session, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="rabic.bridge")
    robot = ScriptedRobot()
    cfg = BridgeConfig(robot_ip="scripted", deadline_us=900, miss_limit=100_000, rt=False)  # in pytest
    session = open_session(ZenohOptions(hub=True, hub_endpoint=hub))
    endpoint = RobotEndpoint(session, robot.meta, CommandLease())
    bridge = FrankaBridge(robot, endpoint, cfg)
    thread = threading.Thread(target=bridge.run, name="bridge", daemon=True)
    thread.start()
    enc = CommandEncoder("test-ctl", 7)
    pub = zsession.declare_publisher(KEYS.command, express=True)

    def answer(sample: zenoh.Sample) -> None:
        msg = decode_state(sample.payload.to_bytes(), 7)
        pub.put(enc.encode(np.full(7, 0.2), msg.seq, msg.seq))

    states, health, subs = subscribe(zsession)
    subs.append(zsession.declare_subscriber(KEYS.state, answer))
    try:
        assert fetch_meta(zsession, ROBOT, 10).scene == "scripted"  # the session has met the hub
        robot_ok(control_request(zsession, ROBOT, "test-ctl", "claim"), "claim")
        wait_for(lambda: robot.starts == 1, 10, "the motion to start")
        robot.fail_at_s = robot.robot_time_s + 0.2
        h = last_health(health, lambda h: h.reflex_reason == "joint_velocity_violation", 10, "the reflex")
        assert h.reflex and h.mode == "reflex" and h.lease_holder == "test-ctl"
        assert any("robot fault (joint_velocity_violation" in r.getMessage() for r in caplog.records)
        assert any("Last states:\n  t=" in r.getMessage() for r in caplog.records)
        t_fault = robot.robot_time_s
        wait_for(lambda: robot.robot_time_s > t_fault + 0.3, 5, "0.3 s in the reflex")
        assert robot.recovers == 0 and robot.starts == 1  # no automatic recovery, no restart
        assert states.last().state.mode == "reflex"

        robot_ok(control_request(zsession, ROBOT, "test", "recover"), "recover")
        wait_for(lambda: robot.starts == 2, 10, "the motion to start again")
        assert robot.recovers == 1  # libfranka's automatic_error_recovery, once, when asked
        wait_for(lambda: states.last().state.mode == "move", 5, "move")

        # an e-stop is the bridge's own safe stop: no libfranka recovery needed afterwards
        robot_ok(control_request(zsession, ROBOT, "test", "estop"), "estop")
        h = last_health(health, lambda h: h.mode == "estop" and h.reflex_reason == "estop", 10, "e-stop")
        wait_for(lambda: not robot.motion, 5, "the motion to finish")
        robot_ok(control_request(zsession, ROBOT, "test", "recover"), "recover")
        wait_for(lambda: robot.starts == 3, 10, "the motion after the e-stop")
        assert robot.recovers == 1

        # restart_scenario: the clock and the counters start over, the motion goes on
        t_before, before = states.last().state.time_s, health.last()
        robot_ok(control_request(zsession, ROBOT, "test", "restart_scenario"), "restart_scenario")
        wait_for(lambda: states.last().state.time_s < t_before - 0.1, 5, "time_s to restart")
        h = last_health(
            health, lambda h: h.seq > before.seq and h.cycles < before.cycles, 5, "counters reset"
        )
        assert not h.reflex and h.mode == "move" and robot.motion
    finally:
        for sub in subs:
            sub.undeclare()
        bridge.stop()
        thread.join(timeout=10)
        endpoint.close()
        session.close()
    assert not thread.is_alive()
    assert not robot.motion  # the stop finished the motion


def test_no_robot_at_the_address_is_a_clear_error(spawn: Callable[..., Proc], hub: str) -> None:
    address = next(random_loopback_addresses())  # nothing listens on its port 1337
    bridge = spawn("bridge", "bridge", "franka", "--robot-ip", address, "--hub", hub)
    assert bridge.popen.wait(timeout=60) == 2
    assert f"no FR3 at {address}" in bridge.output() and "FCI" in bridge.output()


@pytest.mark.skipif(Path("/sys/kernel/realtime").exists(), reason="this kernel has real-time capabilities")
def test_enforcing_real_time_on_a_kernel_without_it_fails_and_says_how_to_fall_back(
    franky_sim: FrankySim, spawn: Callable[..., Proc], hub: str
) -> None:
    bridge = spawn(
        "bridge",
        "bridge", "franka", "--robot-ip", franky_sim.ip, "--realtime-config", "enforce", "--hub", hub,
    )  # fmt: skip
    assert bridge.popen.wait(timeout=60) == 2
    out = bridge.output()
    assert "refused RealtimeConfig.kEnforce" in out and "--realtime-config ignore" in out


# --------------------------------------------------------------------------------------------
INLOOP_ID = "rabic-inloop@fr3"


@pytest.mark.slow
@pytest.mark.parametrize("franky_sim", [SIM_SPEED], indirect=True)
def test_controller_in_the_loop_tracks_publishes_telemetry_keeps_the_lease_and_restarts_after_estop(
    franky_sim: FrankySim, spawn: Callable[..., Proc], hub: str, zsession: zenoh.Session, tmp_path: Path
) -> None:
    record = tmp_path / "record.npz"
    telemetry = Collector(lambda b: decode_telemetry(b, 7))
    tele_sub = zsession.declare_subscriber(KEYS.telemetry, telemetry)
    states, health, subs = subscribe(zsession)
    bridge = start_bridge(
        spawn, franky_sim, hub, record,
        "--tau-ext", "zero", "--deadline-us", "900", "--miss-limit", str(MISS_LIMIT),
        "--controller", "rabic", "--scenario", "D", "--scenario-start",
    )  # fmt: skip
    bridge.wait_output("torque control started", 90)  # at once: nothing to wait for
    assert f"computed in the loop ({INLOOP_ID})" in bridge.output()
    wait_for(lambda: states.last() is not None, 10, "states")
    t_start = state_time(states)
    wait_for(lambda: state_time(states) >= t_start + TRACK_S, 120, f"{TRACK_S} s of tracking")

    # a controller process cannot take the robot over: its claim is refused, naming the holder
    claim = [r for r in control_request(zsession, ROBOT, "rabic@fr3", "claim") if r.responder_id == ROBOT]
    assert claim and not claim[0].ok
    assert claim[0].reason == "lease_held" and claim[0].lease_holder == INLOOP_ID
    last_health(health, lambda h: h.lease_holder == INLOOP_ID and h.mode == "move", 5, "in-loop health")

    # e-stop: damped and finished; recover: the controller restarts on the robot and drives again
    robot_ok(control_request(zsession, ROBOT, "test", "estop"), "estop")
    bridge.wait_output("safe stop (estop) done", 60)
    robot_ok(control_request(zsession, ROBOT, "test", "recover"), "recover")
    wait_for(lambda: bridge.output().count("torque control started") == 2, 60, "the motion to resume")
    bridge.wait_output("restarting rabic on the robot", 10)
    t_resume = state_time(states)
    wait_for(lambda: state_time(states) >= t_resume + RESUME_S, 120, f"{RESUME_S} s after resuming")
    for sub in (*subs, tele_sub):
        sub.undeclare()
    rows = stop_bridge(bridge, record)  # SIGTERM: the shutdown's safe stop, then exit 0
    assert "safe stop (shutdown) done" in bridge.output()

    t = rows["robot_time_s"] - rows["robot_time_s"][0]
    action, outcome = rows["action"], rows["outcome"]
    starts = np.flatnonzero(action == ACTION_CODES[Action.START])
    finishes = np.flatnonzero(action == ACTION_CODES[Action.FINISH])
    assert starts.size == 2 and finishes.size == 2, (starts, finishes)
    np.testing.assert_allclose(rows["q"][starts[0]], SCENARIO_D_Q0_rad, atol=1e-3)  # started at θd(0)
    for k, run in enumerate((np.arange(starts[0], finishes[0]), np.arange(starts[1], finishes[1]))):
        hit = outcome[run] == OUTCOME_HIT
        counted = hit | (outcome[run] == OUTCOME_MISS)
        # in time (generous: a loaded CI machine; `rabic bench bridge` has the figures)
        assert hit.sum() >= 0.9 * counted.sum(), (k, int(hit.sum()), int(counted.sum()))
        # no torque jump and nothing for the bridge to clip: each torque's rate limit runs
        # from what the robot applies (zero at the start, the held torque after a miss)
        answered = run[hit | (run == run[0])]
        np.testing.assert_array_equal(rows["sent"][answered], rows["cmd"][answered])
        assert (np.abs(rows["cmd"][run[0]]) <= STEP_MAX_Nm).all()
        # tracking within the derived bound, in the resumed run after its relaxation too
        track = run if k == 0 else run[t[run] >= t[run[0]] + RESUME_S - 1.0]
        err = np.abs(theta_d(t[track]) - rows["q"][track])
        bound, hold_s = tracking_bound_rad(t[track], np.flatnonzero(outcome[track] == OUTCOME_HIT))
        assert (err.max(axis=0) <= bound).all(), f"run {k}: {err.max(axis=0)} > {bound} (hold {hold_s} s)"

    # telemetry as a controller process sends it: ~50 Hz of robot time, RABIC's signals
    tel = telemetry.snapshot()
    assert {m.controller_id for m in tel} == {INLOOP_ID} and {m.controller for m in tel} == {"rabic"}
    ticks = np.array([m.tick for m in tel])
    assert (np.diff(ticks) > 0).sum() >= 0.9 * (len(ticks) - 1)  # in order (one restart of the count)
    assert len(tel) >= 0.8 * 50.0 * (TRACK_S + RESUME_S)
    assert all(m.psi_hat is not None and np.isfinite(m.psi_hat).all() for m in tel)
    assert max(float(np.abs(m.psi_hat).max()) for m in tel) > 0.0  # it adapts
