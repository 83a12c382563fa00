"""Real time on by default: every thread of a loop process in SCHED_FIFO, the late ones too,
the loop thread a step above them, idle polling of the pinned CPUs where they would halt,
and one warning line that says what was refused when the system refuses it.

Each check runs in a child interpreter (the test process itself stays at normal priority).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rabic_contract.rt import RealtimeConfig

SCRIPT = r"""
import logging, os, sys, threading, time
logging.basicConfig(level=logging.INFO, stream=sys.stdout, format="%(levelname)s %(message)s")
from rabic_contract.rt import RealtimeConfig, RealtimeScope
stop = threading.Event()
early = threading.Thread(target=stop.wait, name="early"); early.start()
with RealtimeScope(RealtimeConfig(enabled=True), "test loop", rescan_s=0.1) as rt:
    late = threading.Thread(target=stop.wait, name="late"); late.start()
    time.sleep(0.6)  # a few rescans
    policies = {int(t): os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")}
    print("FIFO", sum(p == os.SCHED_FIFO for p in policies.values()), "OF", len(policies))
    print("REFUSED", rt.refused)
stop.set(); early.join(); late.join()
"""


def _python(script: str, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess[str]:
    """``script`` in a child interpreter (after ``prefix``, e.g. setpriv) with this path."""
    return subprocess.run(
        [*prefix, sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )


def _run(prefix: list[str]) -> str:
    out = _python(SCRIPT, tuple(prefix))
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_real_time_is_the_commands_default_and_a_library_opt_in() -> None:
    import argparse

    from rabic_contract.rt import add_rt_arguments, add_rt_switch, rt_from_args

    assert not RealtimeConfig().enabled and RealtimeConfig(enabled=True).enabled
    p = argparse.ArgumentParser()
    add_rt_arguments(p)
    assert rt_from_args(p.parse_args([])).enabled
    assert rt_from_args(p.parse_args([])).idle_poll
    assert not rt_from_args(p.parse_args(["--no-rt"])).enabled
    assert not rt_from_args(p.parse_args(["--no-idle-poll"])).idle_poll
    q = argparse.ArgumentParser()
    add_rt_switch(q, "real time")
    assert q.parse_args([]).rt and q.parse_args(["--rt"]).rt and not q.parse_args(["--no-rt"]).rt


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_every_thread_is_fifo_including_threads_started_later() -> None:
    out = _run([])
    fifo_line = next(line for line in out.splitlines() if line.startswith("FIFO"))
    _, fifo, _, total = fifo_line.split()
    assert int(fifo) == int(total) >= 3, out  # main, early, late (and the watcher)
    assert "REFUSED []" in out and "real time: SCHED_FIFO" in out


@pytest.mark.skipif(shutil.which("setpriv") is None or os.geteuid() != 0, reason="needs setpriv and root")
def test_a_refusal_is_one_warning_line_naming_what_and_the_cost() -> None:
    nobody = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "--inh-caps=-all"]
    out = _run(nobody)
    warnings = [line for line in out.splitlines() if line.startswith("WARNING")]
    assert len(warnings) == 1, out
    assert "refused" in warnings[0] and "SCHED_FIFO" in warnings[0] and "reflex" in warnings[0], warnings
    assert "FIFO 0 OF" in out


RESTORE = r"""
import os, threading
from rabic_contract.rt import RealtimeConfig, RealtimeScope
before = os.sched_getscheduler(0), os.sched_getaffinity(0)
with RealtimeScope(RealtimeConfig(enabled=True, cpus=frozenset({0})), "test loop", rescan_s=0.1):
    inside = os.sched_getscheduler(0), os.sched_getaffinity(0)
after = os.sched_getscheduler(0), os.sched_getaffinity(0)
print(before == after, inside[0] == os.SCHED_FIFO, inside[1] == {0})
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_leaving_the_scope_restores_policy_and_cpus() -> None:
    """A loop run in a scope (a test, a benchmark in-process) leaves the process as it was:
    children started afterwards inherit no SCHED_FIFO."""
    out = _python(RESTORE)
    assert out.stdout.split() == ["True", "True", "True"], out.stdout + out.stderr


LOOP_AND_POLL = r"""
import os, threading, time
from rabic_contract.idle_poll import cpus_halt_when_idle
from rabic_contract.rt import LOOP_PRIORITY_STEP, RealtimeConfig, RealtimeScope
stop = threading.Event()
other = threading.Thread(target=stop.wait, name="other"); other.start()
cfg = RealtimeConfig(enabled=True, cpus=frozenset({0}), priority=40)
with RealtimeScope(cfg, "test loop", rescan_s=0.1, loop_thread=True) as rt:
    me = os.sched_getparam(0).sched_priority
    them = os.sched_getparam(other.native_id).sched_priority
    print("PRIO", me, them, LOOP_PRIORITY_STEP)
    pollers = rt.poller_pids
    deadline = time.monotonic() + 10
    while pollers and time.monotonic() < deadline:  # the poller sets its own policy first
        if all(os.sched_getscheduler(p) == os.SCHED_IDLE and os.sched_getaffinity(p) == {0}
               for p in pollers):
            break
        time.sleep(0.01)
    time.sleep(0.2)  # its session and group weight come first
    def lowest_share(p):  # own session, so own autogroup, at the weight of nice 19
        group = f"/proc/{p}/autogroup"
        return os.getsid(p) == p and (not os.path.exists(group) or open(group).read().split()[-1] == "19")
    print("POLL", cpus_halt_when_idle(), rt.idle_polling, len(pollers),
          all(os.sched_getscheduler(p) == os.SCHED_IDLE for p in pollers),
          all(os.sched_getaffinity(p) == {0} for p in pollers),
          all(lowest_share(p) for p in pollers))
stop.set(); other.join()
print("AFTER", [p for p in pollers if os.path.exists(f"/proc/{p}")])
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_loop_thread_runs_above_the_others_and_idle_cpus_are_polled_where_they_would_halt() -> None:
    """The loop thread preempts Zenoh's threads of its own process (a command hand-off wakes
    it at once); where idle CPUs halt (no cpuidle driver) one SCHED_IDLE poller per pinned
    CPU keeps it awake, in a session (autogroup) of its own at nice 19 so that it takes no
    share from other processes, and it is gone when the scope ends."""
    out = _python(LOOP_AND_POLL)
    lines = {line.split()[0]: line.split()[1:] for line in out.stdout.splitlines()}
    assert "PRIO" in lines, out.stdout + out.stderr
    me, them, step = map(int, lines["PRIO"])
    assert (me, them) == (40 + step, 40)
    halts, polling, n, idle, pinned, lowest = lines["POLL"]
    if halts == "True":
        assert (polling, n, idle, pinned, lowest) == ("True", "1", "True", "True", "True"), out.stdout
    else:
        assert (polling, n) == ("False", "0"), out.stdout
    assert lines["AFTER"] == ["[]"], out.stdout


THREAD_COST = r"""
import re, threading, time
from rabic_contract.rt import RealtimeConfig, RealtimeScope

def rss_mb():
    return int(re.search(r"VmRSS:\s+(\d+)", open("/proc/self/status").read()).group(1)) / 1024

def thread_cost():
    r0 = rss_mb()
    t = threading.Thread(target=time.sleep, args=(0.05,)); t.start(); t.join()
    return rss_mb() - r0

with RealtimeScope(RealtimeConfig(enabled=True), "test loop") as rt:
    print(rt.locked, round(thread_cost(), 1))
print(threading.stack_size())
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_a_thread_started_with_memory_locked_costs_its_small_stack_not_8_mib() -> None:
    """With memory locked every new thread's stack is resident for good: a scope gives new
    threads a small stack (the controller's re-claim thread cost 8.7 MB in a soak) and puts
    the default back when it ends."""
    out = _python(THREAD_COST)
    locked, cost_mb, after = out.stdout.split()
    assert locked == "True", out.stdout + out.stderr
    assert float(cost_mb) < 3.0, out.stdout  # 1 MiB stack (+ the thread's own allocations); 8 before
    assert after == "0", out.stdout  # the interpreter's default again


def test_the_kernels_preemption_model_is_read_from_what_the_kernel_says(tmp_path: Path) -> None:
    from rabic_contract.rt import kernel_preemption

    active = tmp_path / "preempt"
    cmdline = tmp_path / "cmdline"
    missing = tmp_path / "missing"
    dynamic = "#1 SMP PREEMPT_DYNAMIC Tue Jan  1 00:00:00 UTC 1980"
    active.write_text("none voluntary (full) lazy\n")
    cmdline.write_text("console=ttyS0 quiet preempt=none panic=1\n")
    # what is active now wins over the boot parameter (root may have switched it since)
    assert kernel_preemption(preempt_file=active, cmdline=cmdline, version=dynamic) == "full"
    assert kernel_preemption(preempt_file=missing, cmdline=cmdline, version=dynamic) == "none"
    assert kernel_preemption(preempt_file=missing, cmdline=missing, version="#1 SMP PREEMPT_RT x") == "rt"
    assert kernel_preemption(preempt_file=missing, cmdline=missing, version="#1 SMP PREEMPT Mon") == "full"
    # a dynamic kernel booted without the parameter runs its built-in default: not known here
    assert kernel_preemption(preempt_file=missing, cmdline=missing, version=dynamic) == ""
