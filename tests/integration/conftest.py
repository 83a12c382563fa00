"""Fixtures for tests with real processes and real Zenoh sessions.

Every process a test starts goes through ``spawn`` and is stopped at teardown (SIGTERM,
then SIGKILL), also when the test fails; every Zenoh session through ``zsession`` is
closed. Wait on events with :func:`wait_for`, never on bare sleeps.
"""

from __future__ import annotations

import re
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from rabic_contract.proc import Child, free_port, rabic_argv
from rabic_contract.zenoh_config import ZenohOptions, open_session

__all__ = ["free_port"]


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


class Proc(Child):
    """A started process (rabic's :class:`~rabic_contract.proc.Child`) with its output in a
    log file, plus what the tests use of it."""

    @property
    def popen(self) -> subprocess.Popen[bytes]:
        """The running process."""
        assert self.proc is not None, f"{self.name} was not started"
        return self.proc

    def wait_output(self, text: str, timeout_s: float = 20.0) -> None:
        """Wait until ``text`` appears in its output (fails if it exits first)."""
        self.wait_for(re.escape(text), timeout_s)


@pytest.fixture
def hub() -> str:
    """A loopback rendezvous endpoint on a free port."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator[Callable[..., Proc]]:
    """Start `rabic ARGS...`; every process is stopped at teardown."""
    procs: list[Proc] = []

    def start(name: str, *args: str, env: dict[str, str] | None = None) -> Proc:
        proc = Proc(name, rabic_argv(*args), tmp_path / f"{name}-{len(procs)}.log", env=env or {})
        procs.append(proc)
        proc.start()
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
