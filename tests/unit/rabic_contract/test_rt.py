"""Real time on by default: every thread of a loop process in SCHED_FIFO, the late ones too,
and one warning line that says what was refused when the system refuses it.

Each check runs in a child interpreter (the test process itself stays at normal priority).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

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


def _run(prefix: list[str]) -> str:
    out = subprocess.run(
        [*prefix, sys.executable, "-c", SCRIPT],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_real_time_is_opt_in() -> None:
    assert not RealtimeConfig().enabled and RealtimeConfig(enabled=True).enabled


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
    out = subprocess.run(
        [sys.executable, "-c", RESTORE],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert out.stdout.split() == ["True", "True", "True"], out.stdout + out.stderr
