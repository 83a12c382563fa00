"""Child processes of `rabic up` and the benchmarks: start, watch, stop cleanly."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import psutil


@dataclass
class Child:
    """One child process with a role name."""

    name: str
    argv: list[str]
    proc: subprocess.Popen[bytes] | None = None
    cpu_affinity: list[int] | None = None
    env: dict[str, str] = field(default_factory=dict)

    def start(self) -> None:
        """Start it (own process group, so a Ctrl-C reaches us first)."""
        env = {**os.environ, **self.env}
        self.proc = subprocess.Popen(self.argv, env=env, start_new_session=True)
        if self.cpu_affinity is not None:
            with contextlib.suppress(psutil.Error, OSError):
                psutil.Process(self.proc.pid).cpu_affinity(self.cpu_affinity)

    @property
    def pid(self) -> int:
        """Its pid."""
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        """Whether it still runs."""
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout_s``; returns the exit code."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=timeout_s)
        return p.returncode


def rabic_argv(*args: str) -> list[str]:
    """argv that runs a `rabic` subcommand with this interpreter."""
    return [sys.executable, "-m", "rabic_cli.main", *args]


def stop_all(children: Sequence[Child], timeout_s: float = 5.0) -> dict[str, int | None]:
    """Stop children in reverse start order; returns their exit codes."""
    return {c.name: c.stop(timeout_s) for c in reversed(children)}


def wait_any(children: Sequence[Child], until: float | None) -> Child | None:
    """Wait until one child exits (returned) or the monotonic time ``until`` passes."""
    while until is None or time.monotonic() < until:
        for c in children:
            if not c.alive():
                return c
        time.sleep(0.1)
    return None
