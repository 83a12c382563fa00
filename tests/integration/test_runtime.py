"""The Zenoh HIL runtime with real processes: emulator and controller at 1 kHz.

Bounds are generous (the machine is a noisy 2-core VM): the tests check behaviour
(sequence matching, miss counting, reflex, recovery, restarts, clean exits), not speed.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from rabic_contract.codec import decode_command, decode_health, decode_state, encode_control, encode_meta
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import (
    REFLEX_COMMUNICATION,
    VERB_RECOVER,
    ControlMsg,
    MetaMsg,
)
from rabic_contract.robot import MODE_MOVE, MODE_REFLEX, RobotMeta
from rabic_contract.zenoh_config import ZenohOptions, open_session
from rabic_scenarios.catalog import get_scenario
from rabic_scenarios.lockstep import run_over_zenoh
from rabic_scenarios.runner import RunOptions, run_inprocess
from tests.integration.conftest import Collector, Proc, wait_for

pytestmark = pytest.mark.integration

KEYS = RobotKeys.for_robot("fr3")


def _observe(session: zenoh.Session, dof: int = 7) -> tuple[Collector, Collector, Collector, list[object]]:
    states = Collector(lambda b: decode_state(b, dof))
    commands = Collector(lambda b: decode_command(b, dof))
    health = Collector(decode_health)
    subs = [
        session.declare_subscriber(KEYS.state, states),
        session.declare_subscriber(KEYS.command, commands),
        session.declare_subscriber(KEYS.health, health),
    ]
    return states, commands, health, subs


def _start_pair(spawn: object, hub: str, *extra: str, miss_limit: int = 20) -> tuple[Proc, Proc]:
    emu = spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, "--miss-limit", str(miss_limit))  # type: ignore[operator]
    ctl = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, *extra)  # type: ignore[operator]
    return emu, ctl


def _send(session: zenoh.Session, verb: str) -> None:
    msg = ControlMsg(sender_id="test-operator", seq=1, t_send_ns=time.monotonic_ns(), verb=verb)
    list(session.get(KEYS.control, payload=encode_control(msg), timeout=2.0))


def test_states_and_commands_flow_with_matching_seqs(spawn, hub, zsession) -> None:
    states, commands, health, _subs = _observe(zsession)
    _start_pair(spawn, hub, miss_limit=100_000)  # not about the reflex: a loaded CI box may miss
    wait_for(lambda: len(commands.snapshot()) > 1500, 30.0, "1500 commands")
    st = {m.seq: m for m in states.snapshot()}
    cmds = commands.snapshot()
    answered = [c for c in cmds if c.state_seq in st]
    assert len(answered) > 0.9 * len(cmds), "commands must answer states that were published"
    # each command answers a state the controller saw; seqs increase
    seqs = [c.state_seq for c in cmds]
    assert all(b > a for a, b in itertools.pairwise(seqs))
    # each command's rate limit runs from the torque applied in the state it answers (1000
    # Nm/s = 1 Nm per 1 ms), so the robot never has to clip one
    steps = [np.max(np.abs(c.tau_Nm - st[c.state_seq].state.tau_cmd_Nm)) for c in answered]
    assert max(steps) <= 1.0 + 1e-9, f"command {max(steps):.3f} Nm from the applied torque"
    assert not any(m.state.torque_limited for m in st.values() if m.state.mode == MODE_MOVE)
    # the robot counts the cycles and its success rate stays high in steady state
    h = wait_for(
        lambda: health.last() if health.last() and health.last().cycles > 1000 else None, 10.0, "health"
    )
    assert h.lease_holder == "rabic@fr3"
    assert h.cycles - h.misses > 100, "commands were applied in time"
    assert not h.rejected, h
    moving = [m for m in states.snapshot() if m.state.mode == MODE_MOVE]
    assert moving, "the robot is driven"
    assert all(np.all(np.isfinite(m.state.q_rad)) for m in moving)


def test_a_unix_socket_hub_carries_the_loop(spawn, tmp_path: Path) -> None:
    # the same-host alternative to the TCP hub (`rabic bench loop --transport unixsock`)
    hub = f"unixsock-stream/{tmp_path / 'hub.sock'}"
    with open_session(ZenohOptions(hub_endpoint=hub)) as session:
        states, commands, health, subs = _observe(session)
        try:
            _start_pair(spawn, hub, miss_limit=100_000)
            wait_for(lambda: len(commands.snapshot()) > 1000, 30.0, "1000 commands over the socket")
            last = health.last
            h = wait_for(lambda: last() if last() and last().cycles > 500 else None, 10.0, "health")
            assert h.lease_holder == "rabic@fr3" and h.cycles - h.misses > 400 and not h.rejected
            st = {m.seq for m in states.snapshot()}
            assert sum(c.state_seq in st for c in commands.snapshot()) > 900
        finally:
            for sub in subs:
                sub.undeclare()  # type: ignore[attr-defined]


def test_paused_controller_trips_reflex_and_recover_resumes(spawn, hub, zsession) -> None:
    states, commands, health, _subs = _observe(zsession)
    _emu, ctl = _start_pair(spawn, hub)
    wait_for(lambda: len(commands.snapshot()) > 500, 30.0, "commands")
    ctl.signal(signal.SIGSTOP)
    try:
        h = wait_for(
            lambda: health.last() if health.last() and health.last().reflex else None, 10.0, "reflex"
        )
        assert h.reflex_reason == REFLEX_COMMUNICATION
        h2 = wait_for(
            lambda: health.last() if health.last().consecutive_misses_max >= 20 else None, 5.0, "20 misses"
        )
        assert h2.misses >= 20
        wait_for(lambda: states.last().state.mode == MODE_REFLEX, 5.0, "state in reflex")
        # in the safe stop the arm comes to rest and every value stays finite
        q_before = states.last().state.q_rad.copy()
        wait_for(
            lambda: np.max(np.abs(states.last().state.dq_rad_per_s)) < 0.05,
            10.0,
            "robot at rest in safe stop",
        )
        assert np.all(np.isfinite(states.last().state.tau_cmd_Nm)) and np.all(np.isfinite(q_before))
    finally:
        ctl.signal(signal.SIGCONT)
    # reflex is held until an explicit recover, even with the controller back
    n = len(commands.snapshot())
    wait_for(lambda: len(commands.snapshot()) > n + 200, 10.0, "controller answering again")
    assert states.last().state.mode == MODE_REFLEX
    _send(zsession, VERB_RECOVER)
    wait_for(lambda: states.last().state.mode == MODE_MOVE, 5.0, "move after recover")
    cycles = health.last().cycles
    wait_for(lambda: health.last().cycles > cycles + 50, 10.0, "driven cycles after recover")


def test_restart_on_moving_robot_has_no_torque_jump(spawn, hub, zsession) -> None:
    states, commands, _health, _subs = _observe(zsession)
    emu, ctl = _start_pair(spawn, hub, miss_limit=100_000)  # keep it moving through the freeze
    wait_for(lambda: len(commands.snapshot()) > 3000, 40.0, "3 s of control")  # joint 1 is moving
    emu.signal(signal.SIGSTOP)  # freeze the robot mid-motion: the controller sees it go stale
    time.sleep(0.15)  # the freeze itself (not a wait for an event)
    emu.signal(signal.SIGCONT)
    ctl.wait_output("stale", 5.0)
    ctl.wait_output("restarting rabic on the moving robot", 5.0)
    wait_for(lambda: len(commands.snapshot()) > 4000, 20.0, "control after the restart")
    by_seq = {m.seq: m.state for m in states.snapshot()}
    cmds = [c for c in commands.snapshot() if c.state_seq in by_seq]
    speeds = [np.max(np.abs(by_seq[c.state_seq].dq_rad_per_s)) for c in cmds]
    assert max(speeds) > 0.05, "the robot was moving"
    # no command steps by more than the rate limit (1000 Nm/s = 1 Nm per 1 ms) from the
    # torque the robot applied in the state it answers, at the restart as anywhere else
    jumps = [np.max(np.abs(c.tau_Nm - by_seq[c.state_seq].tau_cmd_Nm)) for c in cmds]
    assert max(jumps) <= 1.0 + 1e-9, f"torque jump {max(jumps):.3f} Nm"


def test_lockstep_over_zenoh_equals_inprocess(tmp_path: Path) -> None:
    scenario = get_scenario("D")
    opts = RunOptions(duration_s=0.5, write_outputs=False)
    a = run_inprocess(scenario, None, opts)
    b = run_over_zenoh(scenario, tmp_path, opts)
    for key in ("wall_s", "realtime_factor", "transport"):
        a.pop(key)
        b.pop(key)
    assert a == b
    saved = json.loads((tmp_path / "D" / "metrics.json").read_text())
    assert saved["transport"] == "zenoh" and saved["steps"] == 500


def test_dof_mismatch_is_refused(spawn, hub) -> None:
    spawn("emulator", "emulator", "--model", "wmm", "--hub", hub)
    fr3_params = str(Path(__file__).parents[2] / "controller_service" / "params" / "paper_fr3_rabic.toml")
    ctl = spawn("controller", "controller", "--robot", "wmm", "--params", fr3_params, "--hub", hub)
    assert ctl.popen.wait(timeout=30) == 2
    out = ctl.output()
    assert "has 9 joints" in out and "have 7" in out, out


def test_schema_mismatch_is_refused(spawn, hub) -> None:
    meta = RobotMeta(
        robot_id="fake", model="fr3", joint_names=tuple(f"j{i}" for i in range(7)),
        tau_max_Nm=(87.0,) * 7, tau_rate_max_Nm_per_s=(1000.0,) * 7, q_min_rad=(-1.0,) * 7,
        q_max_rad=(1.0,) * 7, dq_max_rad_per_s=(2.0,) * 7,
    )  # fmt: skip
    good = encode_meta(MetaMsg(seq=0, t_send_ns=1, meta=meta))
    future = good.replace(b"\xa1v\x01", b"\xa1v\x02", 1)
    assert future != good
    key = RobotKeys.for_robot("fake").meta
    with open_session(ZenohOptions(hub=True, hub_endpoint=hub)) as robot:  # a fake robot on the hub
        q = robot.declare_queryable(key, lambda query: query.reply(key, future))
        ctl = spawn("controller", "controller", "--robot", "fake", "--hub", hub, "--meta-timeout", "10")
        assert ctl.popen.wait(timeout=30) == 2
        assert "schema version" in ctl.output()
        q.undeclare()


def test_processes_exit_cleanly_on_sigterm(spawn, hub, zsession, tmp_path: Path) -> None:
    _states, commands, _health, _subs = _observe(zsession)
    stats = tmp_path / "controller-stats.npz"
    emu, ctl = _start_pair(spawn, hub, "--stats", str(stats))
    wait_for(lambda: len(commands.snapshot()) > 200, 30.0, "commands")
    assert ctl.stop() == 0
    ctl.wait_output("controller stopped", 1.0)
    assert emu.stop() == 0
    emu.wait_output("emulator stopped", 1.0)
    # the controller's step times (state received → command sent): one per state served
    served = re.search(r"controller stopped: (\d+) states served.*control step .*p50 (\d+)", ctl.output())
    assert served, ctl.output()[-2000:]
    with np.load(stats) as z:
        step_us = z["step_us"]
    assert step_us.size == int(served.group(1)) >= 200
    assert np.all(step_us > 0.0) and np.median(step_us) < 50_000.0, np.percentile(step_us, [50, 99, 100])
    assert abs(np.median(step_us) - int(served.group(2))) <= 0.5 + 0.01 * np.median(step_us)


def test_stopping_the_controller_in_motion_trips_no_reflex(spawn, hub, zsession) -> None:
    """A controller stopped while it drives the robot gives the lease back before it stops
    answering: the robot goes idle with no run of misses at the stop and no reflex (a real
    FR3 would count every unanswered cycle until the reflex)."""
    _states, commands, health, _subs = _observe(zsession)
    # pinned as `rabic up` runs them (idle pollers too, on a VM)
    emu = spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, "--cpus", "1")
    ctl = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, "--cpus", "0")
    wait_for(lambda: len(commands.snapshot()) > 1500, 30.0, "1500 commands")
    before = wait_for(
        lambda: (h := health.last()) is not None and h.lease_holder and h, 5.0, "the lease held"
    )
    assert not before.reflex, before  # the run itself (a loaded machine may miss, not 20 in a row)
    assert ctl.stop() == 0
    t_stop = time.monotonic_ns()
    after = wait_for(
        lambda: next((h for h in health.snapshot() if h.t_send_ns > t_stop + 300_000_000), None),
        10.0,
        "a health 0.3 s after the stop",
    )
    assert after.lease_holder == "" and after.mode != MODE_REFLEX and not after.reflex, after
    assert after.misses - before.misses < 20, (before.misses, after.misses)  # not a reflex's run
    assert after.rejected.get("lease", 0) == before.rejected.get("lease", 0), after.rejected
    assert emu.stop() == 0


def _policies(pid: int) -> dict[int, int]:
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            out[int(tid)] = os.sched_getscheduler(int(tid))
    return out


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_real_time_loop_processes_have_every_thread_fifo(spawn, hub, zsession) -> None:
    """With --rt, every thread of the emulator and the controller, Zenoh's included and those
    started after the loop began, runs SCHED_FIFO (the default); with --no-rt they all run at
    normal priority."""
    states, commands, _health, _subs = _observe(zsession)
    emu = spawn("emulator", "emulator", "--model", "fr3", "--hub", hub, "--rt")
    ctl = spawn("controller", "controller", "--robot", "fr3", "--hub", hub, "--rt")
    wait_for(lambda: len(commands.snapshot()) > 500, 30.0, "500 commands")
    for _ in range(3):  # queries make the robot's and the controller's Zenoh runtime do more work
        list(zsession.get(KEYS.meta, timeout=1.0))
    time.sleep(1.5)  # the watcher rescans every 0.5 s: threads started by those queries included
    for proc in (emu, ctl):
        pol = _policies(proc.popen.pid)
        assert len(pol) >= 5, (proc.name, pol)
        assert set(pol.values()) == {os.SCHED_FIFO}, (proc.name, pol)
    emu.stop()
    ctl.stop()
    emu2 = spawn("emulator-nort", "emulator", "--model", "fr3", "--hub", hub, "--no-rt")
    emu2.wait_output("emulator fr3", 30.0)
    n = len(states.snapshot())
    wait_for(lambda: len(states.snapshot()) > n + 200, 30.0, "the --no-rt emulator's loop")
    assert set(_policies(emu2.popen.pid).values()) == {os.SCHED_OTHER}
