"""`exit_process`: a normal exit's work (threads joined, atexit run, streams flushed) and its
status, then no interpreter teardown; and `rabic`'s entry point's exit statuses."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from rabic_contract.proc import rabic_argv

PROGRAM = textwrap.dedent(
    """
    import atexit, sys, threading, time
    from pathlib import Path
    from rabic_contract.proc import exit_process

    out = Path(sys.argv[1])

    def late_worker():
        time.sleep(0.2)
        with out.open("a") as f:
            f.write("worker done\\n")

    threading.Thread(target=late_worker).start()  # non-daemon: joined before the exit

    def at_exit():
        with out.open("a") as f:
            f.write("atexit ran\\n")

    atexit.register(at_exit)
    sys.stdout.write("buffered, no newline")  # flushed by exit_process
    exit_process(7)
    """
)


def test_exit_process_joins_threads_runs_atexit_flushes_and_returns_the_status(tmp_path: Path) -> None:
    out = tmp_path / "out.txt"
    proc = subprocess.run(
        [sys.executable, "-c", PROGRAM, str(out)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 7, proc.stderr
    assert proc.stdout == "buffered, no newline"
    assert out.read_text().splitlines() == ["worker done", "atexit ran"]


def test_rabic_entry_statuses() -> None:
    ok = subprocess.run([*rabic_argv("scenario", "list")], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "A.1" in ok.stdout
    bad = subprocess.run([*rabic_argv("no-such-command")], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "invalid choice" in bad.stderr
