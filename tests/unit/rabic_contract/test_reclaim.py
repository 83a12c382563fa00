"""The DAMON pause of a loop's real-time scope, on this machine's real DAMON.

Every test reads and writes the kernel's own DAMON files (``/sys/kernel/mm/damon``) and
leaves every context as it found it; where the machine runs no kdamond or the tests do not
run as root they are skipped.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from rabic_contract.reclaim import ReclaimPause, running_contexts

CONTEXTS = running_contexts() if os.geteuid() == 0 else []
pytestmark = pytest.mark.skipif(not CONTEXTS, reason="needs root and a running kdamond (DAMON's sysfs)")


def _pause_reads() -> list[str]:
    return [(c / "pause").read_text().strip() for c in CONTEXTS]


def _set(value: str) -> None:
    for ctx in CONTEXTS:
        (ctx / "pause").write_text(value)
    for kd in {c.parent.parent for c in CONTEXTS}:
        (kd / "state").write_text("commit")


@pytest.fixture(autouse=True)
def _running_before_and_after() -> Iterator[None]:
    """Every test starts and ends with the contexts running (as the machine keeps them)."""
    assert _pause_reads() == ["N"] * len(CONTEXTS), "a context was paused before the test"
    try:
        yield
    finally:
        if _pause_reads() != ["N"] * len(CONTEXTS):
            _set("N")
            pytest.fail("a context was left paused")


def _kdamond_runtime_ns(pid: int) -> int:
    return int(Path(f"/proc/{pid}/schedstat").read_text().split()[0])


def _wait_gone(pid: int, timeout_s: float = 10.0) -> None:
    """Until process ``pid`` has ended (psutil.TimeoutExpired: it has not)."""
    with contextlib.suppress(psutil.NoSuchProcess):  # gone already
        psutil.Process(pid).wait(timeout=timeout_s)


def test_a_pause_stops_kdamond_and_its_end_resumes_it() -> None:
    pause = ReclaimPause()
    try:
        assert pause.present and pause.active and not pause.refused
        assert pause.paused == len(CONTEXTS)
        assert _pause_reads() == ["Y"] * len(CONTEXTS)
        pid = pause.kdamonds[0]
        t0 = _kdamond_runtime_ns(pid)
        time.sleep(1.0)  # a span to measure, not a wait for an event
        ran_ms = (_kdamond_runtime_ns(pid) - t0) / 1e6
        assert ran_ms < 2.0, f"kdamond ran {ran_ms:.1f} ms in 1 s while paused"
        guard = pause.guard_pid
    finally:
        pause.close()
    assert guard is not None
    _wait_gone(guard)
    assert _pause_reads() == ["N"] * len(CONTEXTS)


def test_the_pause_lasts_until_the_last_of_two_holders_leaves() -> None:
    first, second = ReclaimPause(), ReclaimPause()
    try:
        assert first.active and second.active
        assert (first.paused, second.paused) == (len(CONTEXTS), 0)  # the second found them paused
        first.close()
        assert _pause_reads() == ["Y"] * len(CONTEXTS), "resumed while the second still holds it"
    finally:
        first.close()
        second.close()
    assert _pause_reads() == ["N"] * len(CONTEXTS)


HOLDER = """
import sys
from rabic_contract.reclaim import ReclaimPause
p = ReclaimPause()
print(p.guard_pid, p.paused, flush=True)
sys.stdin.read()
"""


def test_the_guard_resumes_when_the_loop_process_is_killed() -> None:
    """SIGKILL to the holder's whole process group (what a test harness or `kill -9 -PGID`
    does): the guard, in a session of its own, outlives it and resumes."""
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert holder.stdout is not None
        guard_pid, paused = (int(x) for x in holder.stdout.readline().split())
        assert paused == len(CONTEXTS) and _pause_reads() == ["Y"] * len(CONTEXTS)
        os.killpg(holder.pid, signal.SIGKILL)
        holder.wait(timeout=10)
        _wait_gone(guard_pid)
        assert _pause_reads() == ["N"] * len(CONTEXTS)
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait(timeout=10)


def test_a_guard_killed_outright_is_made_good_by_the_next_one_to_leave() -> None:
    lost = ReclaimPause()
    guard = lost.guard_pid
    assert guard is not None
    os.kill(guard, signal.SIGKILL)
    _wait_gone(guard)
    lost.close()
    assert _pause_reads() == ["Y"] * len(CONTEXTS)  # nobody was left to resume them
    nxt = ReclaimPause()
    assert nxt.active and nxt.paused == 0
    nxt.close()
    assert _pause_reads() == ["N"] * len(CONTEXTS)


def test_sigterm_to_the_guard_resumes_at_once() -> None:
    pause = ReclaimPause()
    try:
        guard = pause.guard_pid
        assert guard is not None
        os.kill(guard, signal.SIGTERM)
        _wait_gone(guard)
        assert _pause_reads() == ["N"] * len(CONTEXTS)
        assert not pause.active
    finally:
        pause.close()


def test_a_context_its_owner_paused_is_left_alone() -> None:
    _set("Y")  # the owner's pause, before any loop ran
    try:
        pause = ReclaimPause()
        assert pause.active and pause.paused == 0
        pause.close()
        assert _pause_reads() == ["Y"] * len(CONTEXTS), "resumed a context it had not paused"
    finally:
        _set("N")


@pytest.mark.skipif(shutil.which("setpriv") is None, reason="needs setpriv")
def test_without_root_it_is_refused_with_the_reason_and_changes_nothing() -> None:
    code = (
        "from rabic_contract.reclaim import ReclaimPause\n"
        "p = ReclaimPause()\n"
        "print(p.present, p.active, repr(p.refused))\n"
    )
    out = subprocess.run(
        [
            "setpriv",
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            "--inh-caps=-all",
            sys.executable,
            "-c",
            code,
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
        check=True,
    )
    assert out.stdout.split() == ["True", "False", "'needs", "root'"], out.stdout + out.stderr
    assert _pause_reads() == ["N"] * len(CONTEXTS)


SCOPE = r"""
import logging, sys
logging.basicConfig(level=logging.INFO, stream=sys.stdout, format="%(levelname)s %(message)s")
from rabic_contract.reclaim import running_contexts
from rabic_contract.rt import RealtimeConfig, RealtimeScope
pause = [c / "pause" for c in running_contexts()]
with RealtimeScope(RealtimeConfig(enabled=True), "test loop") as rt:
    print("INSIDE", rt.reclaim_paused, *(p.read_text().strip() for p in pause))
print("AFTER", *(p.read_text().strip() for p in pause))
with RealtimeScope(RealtimeConfig(enabled=False), "test loop") as rt:
    print("NO-RT", rt.reclaim_paused, *(p.read_text().strip() for p in pause))
"""


def test_a_real_time_scope_holds_the_pause_and_says_so_and_no_rt_leaves_it_running() -> None:
    out = subprocess.run(
        [sys.executable, "-c", SCOPE],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
        check=True,
    ).stdout
    lines = {line.split()[0]: line.split()[1:] for line in out.splitlines() if line.split()}
    n = len(CONTEXTS)
    assert lines["INSIDE"] == ["True", *["Y"] * n], out
    assert lines["AFTER"] == ["N"] * n, out
    assert lines["NO-RT"] == ["False", *["N"] * n], out
    assert any("real time:" in line and "DAMON reclaim paused" in line for line in out.splitlines()), out
