# mypy: disallow-untyped-calls=False
"""Faults survived, with real processes at 1 kHz: kill -9, SIGSTOP, a disturbing network.

The emulator and the controller run with ``--rt`` (SCHED_FIFO for all their threads, not
pinned, so that they also dodge other real-time loops pinned to a CPU): on a loaded 2-core
machine a normal-priority loop misses deadlines by itself and may trip its reflex before
the fault under test; the tests recover such a reflex before injecting the fault. The
checks are on outcomes (reflex, safe stop, counters, the torque the robot applied) with
generous time bounds; the measured figures are printed (``pytest -s``).
"""

from __future__ import annotations

import itertools
import json
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pytest
import zenoh

from rabic_contract.codec import decode_command, decode_health, decode_state, decode_telemetry, encode_control
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import REFLEX_COMMUNICATION, VERB_RECOVER, ControlMsg, HealthMsg, StateMsg
from rabic_contract.robot import MODE_MOVE, MODE_REFLEX
from tests.integration.conftest import Collector, Proc, free_port, wait_for

pytestmark = pytest.mark.integration

KEYS = RobotKeys.for_robot("fr3")
EMU_RT = ("--rt",)
CTL_RT = ("--rt",)
RATE_NM_PER_TICK = 1.0  # FR3 torque-rate limit 1000 Nm/s at 1 kHz
Spawn = Callable[..., Proc]


@dataclass
class Observer:
    """Everything one session sees of the robot's keys."""

    states: Collector = field(default_factory=lambda: Collector(lambda b: decode_state(b, 7)))
    commands: Collector = field(default_factory=lambda: Collector(lambda b: decode_command(b, 7)))
    health: Collector = field(default_factory=lambda: Collector(decode_health))
    telemetry: Collector = field(default_factory=lambda: Collector(lambda b: decode_telemetry(b, 7)))
    subs: list[Any] = field(default_factory=list)

    def attach(self, session: zenoh.Session) -> Observer:
        for name in ("states", "commands", "health", "telemetry"):
            key = getattr(KEYS, name.rstrip("s") if name != "health" else name)
            self.subs.append(session.declare_subscriber(key, getattr(self, name)))
        return self

    def state(self) -> StateMsg:
        s: StateMsg = self.states.last()
        return s

    def last_health(self) -> HealthMsg:
        h: HealthMsg = self.health.last()
        return h


def _recover(session: zenoh.Session) -> None:
    msg = ControlMsg(sender_id="test-operator", seq=1, t_send_ns=time.monotonic_ns(), verb=VERB_RECOVER)
    list(session.get(KEYS.control, payload=encode_control(msg), timeout=2.0))


def _moving(obs: Observer, session: zenoh.Session, commands: int = 1000) -> None:
    """Wait until the controller drives the robot steadily (in move, success rate ≥ 0.8);
    recover a reflex that the loaded machine tripped before the fault under test."""
    wait_for(lambda: len(obs.commands.snapshot()) > commands, 60.0, f"{commands} commands")

    def steady() -> bool:
        st = obs.state().state
        if st.mode == MODE_REFLEX:
            _recover(session)
            time.sleep(0.3)
            return False
        return st.mode == MODE_MOVE and st.success_rate >= 0.8

    wait_for(steady, 30.0, "the robot driven steadily", poll_s=0.05)


def _finite(msg: StateMsg) -> bool:
    s = msg.state
    arrays = (s.q_rad, s.dq_rad_per_s, s.tau_cmd_Nm, s.tau_measured_Nm, s.tau_ext_Nm, s.pose_ee)
    return all(bool(np.isfinite(a).all()) for a in arrays) and bool(np.isfinite(s.contact_force_N))


def _restart_step(obs: Observer, after_seq: int, n: int = 3) -> float:
    """Largest |command − torque the robot applied in the state it answers| [Nm] over the
    first ``n`` commands answering states after ``after_seq`` outside a safe stop: the
    torque step of a controller restart (later commands may drift from the applied torque
    when the loaded machine makes the robot miss some: the robot's own limiter clips that)."""
    by_seq = {m.seq: m.state for m in obs.states.snapshot() if m.seq > after_seq}
    steps = [
        float(np.max(np.abs(c.tau_Nm - by_seq[c.state_seq].tau_cmd_Nm)))
        for c in obs.commands.snapshot()
        if c.state_seq in by_seq and by_seq[c.state_seq].mode != MODE_REFLEX
    ][:n]
    assert len(steps) == n, "commands after the restart"
    return max(steps)


def _xi1_max(obs: Observer, t0_ns: int, t1_ns: int) -> float:
    """Largest |ξ1| = |e + μ∫e| [rad] in the telemetry sent in [t0, t1): where an
    integrator winds up."""
    tel = [t for t in obs.telemetry.snapshot() if t0_ns <= t.t_send_ns < t1_ns]
    assert tel, "telemetry in the interval"
    return max(float(np.max(np.abs(t.xi1))) for t in tel)


# ---------------------------------------------------------------- kill -9 of the controller


def test_controller_kill9_reflex_safe_stop_and_recover(
    spawn: Spawn, hub: str, zsession: zenoh.Session
) -> None:
    obs = Observer().attach(zsession)
    spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, *EMU_RT)
    ctl = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, *CTL_RT)
    _moving(obs, zsession, 2000)
    t_kill = time.monotonic_ns()
    ctl.signal(signal.SIGKILL)
    ctl.popen.wait(timeout=10)

    first = wait_for(
        lambda: next((m for m in obs.states.snapshot() if m.t_send_ns > t_kill and m.state.reflex), None),
        10.0,
        "a state in reflex after the kill",
    )
    to_reflex_ms = (first.t_send_ns - t_kill) * 1e-6
    assert to_reflex_ms < 500.0, f"reflex {to_reflex_ms:.0f} ms after the kill"
    h = wait_for(
        lambda: next((h for h in obs.health.snapshot() if h.t_send_ns > first.t_send_ns), None), 5.0, "health"
    )
    assert h.reflex and h.reflex_reason == REFLEX_COMMUNICATION and h.mode == MODE_REFLEX
    assert h.consecutive_misses == 20, "the reflex trips at the 20th consecutive miss"
    # the 20 cycles before the reflex reused the last torque (FCI semantics)
    by_seq = {m.seq: m for m in obs.states.snapshot()}
    held = [by_seq[s] for s in range(first.seq - 20, first.seq) if s in by_seq]
    assert len(held) >= 15 and all(m.state.mode == MODE_MOVE for m in held)  # (as seen by this test)
    steps = [np.max(np.abs(b.state.tau_cmd_Nm - a.state.tau_cmd_Nm)) for a, b in itertools.pairwise(held)]
    assert max(steps) <= RATE_NM_PER_TICK + 1e-9
    if not any(m.state.torque_limited for m in held):
        assert max(steps) == 0.0, "the held torque is the last command, unchanged"

    # the safe stop: the arm comes to rest, every value stays finite, state and health go on
    wait_for(lambda: np.max(np.abs(obs.state().state.dq_rad_per_s)) < 0.02, 10.0, "the arm at rest")
    n_health, n_seq = len(obs.health.snapshot()), obs.state().seq
    time.sleep(1.0)  # one second of safe stop, observed
    after = [m for m in obs.states.snapshot() if m.t_send_ns > t_kill]
    assert all(_finite(m) for m in after)
    assert len(obs.health.snapshot()) - n_health >= 3, "and its health (10 Hz)"
    assert obs.state().seq - n_seq > 500, "the robot goes on publishing its state in the safe stop"
    assert obs.state().state.mode == MODE_REFLEX

    # a new controller (same id: the lease is its own), then recover: resumes without a step
    ctl2 = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, *CTL_RT)
    ctl2.wait_output("controller 'rabic@fr3'", 30.0)
    n_cmd = len(obs.commands.snapshot())
    wait_for(lambda: len(obs.commands.snapshot()) > n_cmd + 200, 20.0, "the new controller answering")
    assert obs.state().state.mode == MODE_REFLEX, "the reflex holds until recover"
    seq_recover = obs.state().seq
    _recover(zsession)
    wait_for(lambda: obs.state().state.mode == MODE_MOVE, 5.0, "move after recover")
    n_cmd = len(obs.commands.snapshot())
    wait_for(lambda: len(obs.commands.snapshot()) > n_cmd + 1000, 20.0, "1 s of control after recover")
    step = _restart_step(obs, seq_recover)
    assert step <= RATE_NM_PER_TICK + 1e-9, f"torque step {step:.3f} Nm"
    print(
        f"\nkill -9 controller: reflex {to_reflex_ms:.1f} ms after the kill (20 misses), arm at rest, "
        f"{len(after)} finite states; after recover the torque step is {step:.3f} Nm"
    )


# ---------------------------------------------------------------- kill -9 of the emulator


def test_emulator_kill9_controller_waits_and_resumes(spawn: Spawn, hub: str, zsession: zenoh.Session) -> None:
    obs = Observer().attach(zsession)
    emu = spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, *EMU_RT)
    ctl = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, *CTL_RT)
    _moving(obs, zsession)
    t_kill = time.monotonic()
    emu.signal(signal.SIGKILL)
    emu.popen.wait(timeout=10)
    ctl.wait_output("stale: no state for", 5.0)
    t_seen = time.monotonic()
    silence_ms = float(re.findall(r"stale: no state for (\d+) ms", ctl.output())[-1])
    assert 50.0 <= silence_ms < 150.0, "stale after 50 ms of silence (5 ms watch period, loaded machine)"
    assert t_seen - t_kill < 3.0

    # waiting for the robot costs (almost) no CPU
    proc = psutil.Process(ctl.popen.pid)
    c0, w0 = sum(proc.cpu_times()[:2]), time.monotonic()
    time.sleep(1.0)  # the measurement interval
    cpu = (sum(proc.cpu_times()[:2]) - c0) / (time.monotonic() - w0)
    assert cpu < 0.2, f"the waiting controller uses {cpu:.0%} of a core"

    # a new emulator: the controller claims it again and drives it
    n_back = ctl.output().count("is back")
    spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, *EMU_RT)
    wait_for(lambda: ctl.output().count("is back") > n_back, 40.0, "the controller: robot back")
    h = wait_for(
        lambda: next(
            (x for x in obs.health.snapshot()[-5:] if x.lease_holder == "rabic@fr3" and x.cycles > 500), None
        ),
        20.0,
        "the new robot driven by the controller",
    )
    assert h.rejected.get("lease", 0) < 200, "the controller claimed the new robot's lease at once"
    assert "restarting rabic on the moving robot" in ctl.output()
    print(
        f"\nkill -9 emulator: controller reported stale after {silence_ms:.0f} ms of silence, "
        f"{(t_seen - t_kill) * 1e3:.0f} ms after the kill; {cpu:.1%} of a core while waiting; "
        f"new robot driven ({h.cycles} cycles, {h.rejected.get('lease', 0)} commands before the re-claim)"
    )


# ---------------------------------------------------------------- SIGSTOP for 100 ms


def _freeze(proc: Proc, seconds: float) -> None:
    proc.signal(signal.SIGSTOP)
    try:
        time.sleep(seconds)  # the freeze itself
    finally:
        proc.signal(signal.SIGCONT)


def test_controller_frozen_100ms(spawn: Spawn, hub: str, zsession: zenoh.Session) -> None:
    obs = Observer().attach(zsession)
    spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, *EMU_RT)
    ctl = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, *CTL_RT)
    _moving(obs, zsession, 2000)
    before = obs.last_health()
    t0 = time.monotonic_ns()
    _freeze(ctl, 0.1)
    h = wait_for(
        lambda: next((x for x in obs.health.snapshot() if x.t_send_ns > t0 and x.reflex), None), 5.0, "reflex"
    )
    assert h.misses - before.misses >= 20 and h.reflex_reason == REFLEX_COMMUNICATION
    assert h.consecutive_misses == 20
    # the backlog the controller answers after SIGCONT arrives in the safe stop: not counted;
    # meanwhile the controller computes on the stopped arm and ξ1 grows with the error (its
    # rate limit runs from the brake torque the robot applies, so anti-windup holds ∫e on the
    # clipped joints; e alone still grows as θr moves on)
    t_reflex = time.monotonic_ns()
    # the reflex, observed for 1.2 s: long enough for μ∫e to wind up well past the restart's
    # ξ1 wherever on the joint-1 sweep the freeze lands (0.6 s gave 0.15 rad near its turn)
    time.sleep(1.2)
    late = obs.last_health()
    assert late.stale == h.stale and late.misses == h.misses
    wound = _xi1_max(obs, t_reflex + 300_000_000, time.monotonic_ns())
    seq_recover = obs.state().seq
    restarts = ctl.output().count("restarting rabic")
    _recover(zsession)
    wait_for(lambda: obs.state().state.mode == MODE_MOVE, 5.0, "move after recover")
    t1 = time.monotonic_ns()
    n_cmd = len(obs.commands.snapshot())
    wait_for(lambda: len(obs.commands.snapshot()) > n_cmd + 1000, 20.0, "1 s of control")
    assert ctl.popen.poll() is None, "the controller survived"
    assert ctl.output().count("restarting rabic") > restarts, "the controller restarts after the safe stop"
    step = _restart_step(obs, seq_recover)
    assert step <= RATE_NM_PER_TICK + 1e-9, f"torque step {step:.3f} Nm"
    fresh = _xi1_max(obs, t1, t1 + 40_000_000)  # ξ1 restarts at 0 (offset −e(t0), ∫e cleared)
    assert fresh < 0.5 * wound, f"ξ1 {fresh:.4f} rad after the restart vs {wound:.4f} wound up in the reflex"
    print(
        f"\nSIGSTOP controller 100 ms: reflex after {h.consecutive_misses} consecutive misses, "
        f"{late.stale - h.stale} of the backlog counted in the safe stop; ξ1 wound up to {wound:.3f} rad "
        f"in the reflex, {fresh:.4f} rad after the restart; torque step after recover {step:.3f} Nm"
    )


def test_emulator_frozen_100ms(spawn: Spawn, hub: str, zsession: zenoh.Session) -> None:
    # A loaded CI machine can add a second stall of its own right after the freeze (seen as
    # 20 consecutive misses): the experiment is done again, at most three times, on a fresh pair.
    for attempt in range(3):
        procs: list[Proc] = []
        obs = Observer().attach(zsession)
        try:
            _emulator_frozen_100ms(spawn, hub, zsession, obs, procs, attempt)
            return
        except AssertionError:
            if attempt == 2:
                raise
        finally:
            for sub in obs.subs:
                sub.undeclare()
            for proc in procs:
                proc.stop()  # the next attempt needs the hub's port


def _emulator_frozen_100ms(
    spawn: Spawn, hub: str, zsession: zenoh.Session, obs: Observer, procs: list[Proc], attempt: int
) -> None:
    emu = spawn(f"emulator-{attempt}", "emulator", "--model", "fr3", "--hub", hub, *EMU_RT)
    ctl = spawn(f"controller-{attempt}", "controller", "--robot", "fr3", "--hub", hub, *CTL_RT)
    procs += [ctl, emu]
    _moving(obs, zsession, 2000)
    t0 = time.monotonic_ns()
    seq0 = obs.state().seq
    _freeze(emu, 0.1)
    t1 = time.monotonic_ns()
    ctl.wait_output("stale: no state for", 5.0)
    ctl.wait_output("restarting rabic on the moving robot", 5.0)
    h = wait_for(
        lambda: next((x for x in obs.health.snapshot() if x.t_send_ns > t1 + 500_000_000), None),
        5.0,
        "health",
    )
    assert h.jitter_us.max_us > 80_000, "the freeze shows as tick lateness in health"
    assert not h.reflex and h.consecutive_misses_max < 20, "a 100 ms robot freeze is no reflex"
    n_cmd = len(obs.commands.snapshot())
    wait_for(lambda: len(obs.commands.snapshot()) > n_cmd + 1000, 20.0, "1 s of control")
    assert emu.popen.poll() is None and ctl.popen.poll() is None
    # the lost ticks are skipped, not simulated in a burst: no jump in simulated time
    states = [m for m in obs.states.snapshot() if m.seq > seq0 - 5]
    dt = [b.state.time_s - a.state.time_s for a, b in itertools.pairwise(states) if b.seq == a.seq + 1]
    assert max(dt) < 1.5e-3
    # (the torque across this restart is test_runtime's test_restart_on_moving_robot_...)
    # the controller restarted on the robot's return: ξ1 starts over at 0 and stays within
    # what steady tracking gave before (twice, for the restart transient)
    steady = _xi1_max(obs, t0 - 1_000_000_000, t0)
    fresh = _xi1_max(obs, t1, t1 + 300_000_000)
    assert fresh <= 2.0 * steady + 1e-3, (steady, fresh)
    print(
        f"\nSIGSTOP emulator 100 ms: controller stale + restart, robot tick lateness "
        f"{h.jitter_us.max_us / 1e3:.0f} ms in health, longest miss run {h.consecutive_misses_max}, "
        f"no reflex; ξ1 {fresh:.4f} rad after the restart (steady {steady:.4f})"
    )


# ---------------------------------------------------------------- a disturbing network


@pytest.fixture
def relay(tmp_path: Path, hub: str) -> Iterator[tuple[str, Path, subprocess.Popen[bytes]]]:
    """The relay between the robot's hub and a controller hub; stopped at teardown."""
    controller_hub = f"tcp/127.0.0.1:{free_port()}"
    report = tmp_path / "relay.json"
    log = open(tmp_path / "relay.log", "wb")  # noqa: SIM115 - closed below
    argv = [sys.executable, "-m", "tests.integration.netrelay", "--robot-hub", hub]
    argv += ["--controller-hub", controller_hub, "--report", str(report), "--rt"]
    argv += ["--start-after", "1000", "--window", "2000", "--every", "20", "--gap", "200"]
    proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
    try:
        yield controller_hub, report, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        log.close()


def _applied(states: dict[int, StateMsg], cmds: dict[int, Any], k: int) -> str:
    """What the robot did at state k, seen in state k+1: ``hit`` (applied the command
    answering k), ``held`` (kept the torque), ``other`` (anything else), ``unknown``."""
    a, b, c = states.get(k), states.get(k + 1), cmds.get(k)
    if a is None or b is None or a.state.torque_limited or b.state.torque_limited:
        return "unknown"
    new, old = b.state.tau_cmd_Nm, a.state.tau_cmd_Nm
    if c is not None and np.array_equal(new, c.tau_Nm):
        return "unknown" if np.array_equal(new, old) else "hit"
    return "held" if np.array_equal(new, old) else "other"


def test_network_disturbance_is_counted_exactly(
    spawn: Spawn, hub: str, zsession: zenoh.Session, relay: tuple[str, Path, subprocess.Popen[bytes]]
) -> None:
    """Drops, delays, duplicates and reorderings between robot and controller: the robot's
    counters match what the relay did, and it never applies a command for an older state.

    Per event: a dropped or reordered state, or a dropped command, is one miss (the
    controller, which ignores a state older than one it served, never answers it); a
    delayed or reordered command is one miss and one stale; a duplicate is one stale.
    A command that is late by itself (the loaded machine) is a miss and a stale. Hence,
    exactly: Δmisses − Δstale = drop_state + reorder_state + drop_cmd − dup_cmd, over any
    span without a reflex (which stops the counting) between two health messages.
    """
    controller_hub, report, relay_proc = relay
    obs = Observer().attach(zsession)  # on the robot's side of the relay
    spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, *EMU_RT)
    wait_for(lambda: obs.states.snapshot(), 30.0, "states")
    ctl = spawn("controller", "controller", "--robot", "fr3", "--hub", controller_hub, *CTL_RT)
    view = _RelayView(obs, report)

    def enough() -> Segment | None:
        if obs.states.last() is not None and obs.state().state.mode == MODE_REFLEX:
            _recover(zsession)  # a reflex of the loaded machine: go on with the next span
            time.sleep(0.3)
        assert relay_proc.poll() is None, "the relay runs"
        seg = view.best_segment()
        return seg if seg is not None and min(seg.n.values()) >= 3 else None

    seg = wait_for(enough, 60.0, "a reflex-free span with 3 events of each kind", poll_s=0.2)
    n = seg.n
    expected = n["drop_state"] + n["reorder_state"] + n["drop_cmd"] - n["dup_cmd"]
    assert seg.d_miss - seg.d_stale == expected, (seg.d_miss, seg.d_stale, n)
    assert (
        seg.d_miss >= n["drop_state"] + n["reorder_state"] + n["drop_cmd"] + n["delay_cmd"] + n["reorder_cmd"]
    )
    assert seg.d_stale >= n["delay_cmd"] + n["reorder_cmd"] + n["dup_cmd"]
    v = seg.verdicts
    assert v.get("other", 0) == 0, "a state applied a torque that was neither its command nor the held one"
    assert v.get("event:hit", 0) == 0, "a disturbed command (or one for a disturbed state) was applied"
    assert ctl.popen.poll() is None
    print(
        f"\nrelay, ticks {seg.h0.tick}..{seg.h1.tick}: events {n}; robot counted {seg.d_miss} misses, "
        f"{seg.d_stale} stale (misses - stale = {seg.d_miss - seg.d_stale}, expected {expected}); "
        f"states checked {dict(sorted(v.items()))}"
    )


@dataclass
class Segment:
    """A reflex-free span between two clean health messages, and what happened in it."""

    h0: HealthMsg
    h1: HealthMsg
    n: dict[str, int]
    d_miss: int
    d_stale: int
    verdicts: dict[str, int]


class _RelayView:
    """What the robot's side saw, against what the relay reports it did."""

    def __init__(self, obs: Observer, report: Path) -> None:
        self.obs, self.report = obs, report
        self.states: dict[int, StateMsg] = {}
        self.cmds: dict[int, Any] = {}

    def clean(self, h: HealthMsg, events: dict[int, str]) -> bool:
        """A health message sent after a hit (the command for state T−1 applied in state
        T) and with no event in the 8 ticks before it (a delayed command arrives 5 ticks
        late): the controller answers in order and the relay forwards in order away from
        its events, so every earlier command had arrived and none is still on its way to be
        counted after the message."""
        t = h.tick
        return _applied(self.states, self.cmds, t - 1) == "hit" and not any(t - 8 <= s < t for s in events)

    def best_segment(self) -> Segment | None:
        if not self.report.exists():
            return None
        rep = json.loads(self.report.read_text())
        if not rep["windows"]:
            return None
        self.states.update((m.seq, m) for m in self.obs.states.snapshot())
        for c in self.obs.commands.snapshot():
            self.cmds.setdefault(c.state_seq, c)  # the first copy is the one that counts
        events = {int(s): k for s, k in rep["events"].items()}
        start = rep["windows"][0][0] - 50
        marks = [h for h in self.obs.health.snapshot() if h.tick >= start and not h.reflex]
        marks = [h for h in marks if self.clean(h, events)]
        if len(marks) < 2:
            return None
        # bad[k]: ticks up to k that are not a move state seen by the test (a reflex, its
        # recovery, or a state the test did not receive)
        end = marks[-1].tick + 1
        ok = [k in self.states and self.states[k].state.mode == MODE_MOVE for k in range(start, end + 1)]
        bad = list(itertools.accumulate((not x for x in ok), initial=0))
        best = None
        for i, h0 in enumerate(marks):
            for h1 in marks[i + 1 :]:
                if bad[h1.tick + 1 - start] - bad[h0.tick - start] > 0:
                    break
                if best is None or h1.tick - h0.tick > best[1].tick - best[0].tick:
                    best = (h0, h1)
        if best is None:
            return None
        h0, h1 = best
        n = {k: len([s for s in v if h0.tick <= s < h1.tick]) for k, v in rep["done"].items()}
        verdicts: dict[str, int] = {}
        for k in range(h0.tick, h1.tick - 1):
            v = _applied(self.states, self.cmds, k)
            verdicts[v] = verdicts.get(v, 0) + 1
            if events.get(k, "dup_cmd") != "dup_cmd":  # the state of an event not to be applied
                verdicts[f"event:{v}"] = verdicts.get(f"event:{v}", 0) + 1
        return Segment(h0, h1, n, h1.misses - h0.misses, h1.stale - h0.stale, verdicts)
