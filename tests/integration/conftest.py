"""Fixtures for tests with real processes and real Zenoh sessions.

Every process a test starts goes through ``spawn`` and is stopped at teardown (SIGTERM,
then SIGKILL), also when the test fails; every Zenoh session through ``zsession`` is
closed. Wait on events with :func:`wait_for`, never on bare sleeps.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh

from rabic_contract.zenoh_config import ZenohOptions, open_session


def free_port() -> int:
    """A free TCP port on loopback."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(pred: Callable[[], Any], timeout_s: float, what: str, poll_s: float = 0.01) -> Any:
    """Poll ``pred`` until it returns something truthy; fail with ``what`` on timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.1f} s waiting for {what}")
        time.sleep(poll_s)


@dataclass
class Proc:
    """A started `rabic` process and its captured output."""

    name: str
    popen: subprocess.Popen[str]
    log_path: Path
    lines: list[str] = field(default_factory=list)

    def output(self) -> str:
        """Everything it printed so far (stdout and stderr)."""
        return self.log_path.read_text(errors="replace")

    def wait_output(self, text: str, timeout_s: float = 20.0) -> None:
        """Wait until ``text`` appears in its output."""
        wait_for(
            lambda: text in self.output() or self.popen.poll() is not None,
            timeout_s,
            f"{self.name}: {text!r}",
        )
        if text not in self.output():
            raise AssertionError(
                f"{self.name} exited ({self.popen.returncode}) before printing {text!r}:\n{self.output()}"
            )

    def signal(self, sig: int) -> None:
        """Send a signal."""
        if self.popen.poll() is None:
            self.popen.send_signal(sig)

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM and wait (SIGKILL after ``timeout_s``); returns the exit code."""
        p = self.popen
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGCONT)  # a SIGSTOPped process cannot handle SIGTERM
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=timeout_s)
        return int(p.returncode)


@pytest.fixture
def hub() -> str:
    """A loopback rendezvous endpoint on a free port."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator[Callable[..., Proc]]:
    """Start `rabic ARGS...`; every process is stopped at teardown."""
    procs: list[Proc] = []

    def start(name: str, *args: str, env: dict[str, str] | None = None) -> Proc:
        log_path = tmp_path / f"{name}-{len(procs)}.log"
        fh = open(log_path, "w")  # noqa: SIM115 - closed by the child's exit
        popen = subprocess.Popen(
            [sys.executable, "-m", "rabic_cli.main", *args],
            stdout=fh,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
        )
        fh.close()
        proc = Proc(name, popen, log_path)
        procs.append(proc)
        return proc

    yield start
    for proc in reversed(procs):
        proc.stop()


@pytest.fixture
def zsession(hub: str) -> Iterator[zenoh.Session]:
    """A Zenoh session connected to ``hub``; closed at teardown."""
    session = open_session(ZenohOptions(hub_endpoint=hub))
    try:
        yield session
    finally:
        session.close()


class Collector:
    """Collects decoded samples of one key from a callback subscriber (thread-safe)."""

    def __init__(self, decode: Callable[[bytes], Any]) -> None:
        self.decode = decode
        self.items: list[Any] = []
        self.errors = 0
        self._lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        try:
            item = self.decode(sample.payload.to_bytes())
        except Exception:
            self.errors += 1
            return
        with self._lock:
            self.items.append(item)

    def snapshot(self) -> list[Any]:
        """A copy of what was collected."""
        with self._lock:
            return list(self.items)

    def last(self) -> Any:
        """The newest item (None if none)."""
        with self._lock:
            return self.items[-1] if self.items else None
