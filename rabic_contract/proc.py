"""Process plumbing shared by the services, the CLI, the benchmarks and the tests: run a
loop in a thread until a signal (:func:`run_until_signal`), end a process that used Zenoh
(:func:`exit_process`), and start, watch and stop child processes (:class:`Child`)."""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, NoReturn, Self

from rabic_contract.errors import RabicError


def run_until_signal(target: Callable[[], Any], stop: Callable[[], None], *, name: str = "loop") -> Any:
    """Run ``target`` in a thread; on SIGINT/SIGTERM call ``stop`` and wait for it.

    The main thread only waits (so Python signal handlers run even while ``target`` is
    blocked in native code). Returns what ``target`` returned; re-raises its exception.
    """
    result: dict[str, Any] = {}

    def body() -> None:
        try:
            result["value"] = target()
        except BaseException as exc:
            result["error"] = exc

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del frame
        result.setdefault("signal", signum)
        stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    thread = threading.Thread(target=body, name=name, daemon=True)
    thread.start()
    try:
        while thread.is_alive():
            thread.join(timeout=0.2)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    if "error" in result:
        raise result["error"]
    return result.get("value")


def exit_process(code: int) -> NoReturn:
    """End this process as a normal exit does, but without the interpreter's teardown.

    Zenoh's native threads can call into Python (a late sample, dropping a callback) while
    the interpreter finalizes; Python 3.11 ends such a thread with ``pthread_exit``, whose
    forced unwind through Rust's frames aborts the process (SIGABRT, "FATAL: exception not
    rethrown") after all its work is done: seen once in ~5 test-suite runs, a controller that
    had closed its session and logged "controller stopped". So, in the order of a normal exit:
    the non-daemon threads are joined and the ``atexit`` handlers run (logging's flush among
    them) with the interpreter whole, the standard streams are flushed, and the process ends
    with ``os._exit(code)``. For a program's entry point only (never inside a library call).
    """
    main = threading.main_thread()
    for t in threading.enumerate():
        if t is not main and not t.daemon and t is not threading.current_thread():
            t.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def exit_code(exc: SystemExit) -> int:
    """The exit status ``sys.exit(arg)`` gives (a message is printed to stderr, status 1)."""
    if exc.code is None or isinstance(exc.code, int):
        return int(exc.code or 0)
    print(exc.code, file=sys.stderr)
    return 1


def rabic_argv(*args: str) -> list[str]:
    """argv that runs a `rabic` subcommand with this interpreter (``python -m rabic_cli.main``:
    works in a venv that is not activated, and in a checkout that is not installed)."""
    return [sys.executable, "-m", "rabic_cli.main", *args]


def free_port() -> int:
    """A free TCP port on loopback (for a private hub or a server of a test or benchmark)."""
    return free_ports(1)[0]


def free_ports(n: int) -> list[int]:
    """``n`` distinct free TCP ports on loopback. Each is held until all are chosen:
    :func:`free_port` called ``n`` times may return the same port twice (a port is free
    again once its probe socket closes)."""
    with contextlib.ExitStack() as stack:
        socks = [stack.enter_context(socket.socket()) for _ in range(n)]
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [int(s.getsockname()[1]) for s in socks]


class ChildError(RabicError, RuntimeError):
    """A child process exited, or did not print what was awaited in time."""


@dataclass
class Child:
    """One child process with a role name: started in its own session (a Ctrl-C reaches the
    parent first), its output in ``log_path`` or inherited, stopped with SIGTERM then SIGKILL.

    Attributes:
        name: role, for messages.
        argv: the command line.
        log_path: where stdout and stderr go (None: inherited from the parent).
        env: variables added to the parent's environment.
        cpus: pin the child (and every thread it starts) to these CPUs at start.
        cwd: its working directory (None: the parent's).
    """

    name: str
    argv: list[str]
    log_path: Path | None = None
    env: dict[str, str] = field(default_factory=dict)
    cpus: frozenset[int] = field(default_factory=frozenset)
    cwd: Path | None = None
    proc: subprocess.Popen[bytes] | None = field(default=None, init=False, repr=False)

    def start(self) -> Self:
        """Start it; returns itself."""
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **self.env}
        if self.log_path is None:
            self.proc = subprocess.Popen(self.argv, env=env, cwd=self.cwd, start_new_session=True)
        else:
            with open(self.log_path, "wb") as fh:
                self.proc = subprocess.Popen(
                    self.argv,
                    env=env,
                    cwd=self.cwd,
                    stdout=fh,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
        if self.cpus:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(self.proc.pid, set(self.cpus))
        return self

    def _popen(self) -> subprocess.Popen[bytes]:
        if self.proc is None:
            raise ChildError(f"{self.name} was not started")
        return self.proc

    @property
    def pid(self) -> int:
        """Its pid.

        Raises:
            ChildError: not started.
        """
        return self._popen().pid

    @property
    def returncode(self) -> int | None:
        """Its exit code (None while it runs or before it started)."""
        return None if self.proc is None else self.proc.poll()

    def alive(self) -> bool:
        """Whether it runs."""
        return self.proc is not None and self.proc.poll() is None

    def output(self) -> str:
        """What it printed so far (``""`` when its output is inherited)."""
        if self.log_path is None or not self.log_path.exists():
            return ""
        return self.log_path.read_text(errors="replace")

    def wait_for(self, pattern: str | re.Pattern[str], timeout_s: float) -> re.Match[str]:
        """Wait until its output matches ``pattern``; returns the match.

        Raises:
            ChildError: it exited first, or ``timeout_s`` passed.
        """
        rx = re.compile(pattern) if isinstance(pattern, str) else pattern
        deadline = time.monotonic() + timeout_s
        while True:
            m = rx.search(self.output())
            if m:
                return m
            if not self.alive():
                raise ChildError(
                    f"{self.name} exited ({self.returncode}) before printing {rx.pattern!r}:\n"
                    f"{self.output()[-2000:]}"
                )
            if time.monotonic() > deadline:
                tail = self.output()[-2000:]
                raise ChildError(f"{self.name}: no {rx.pattern!r} within {timeout_s:.0f} s:\n{tail}")
            time.sleep(0.05)

    def wait(self, timeout_s: float) -> int | None:
        """Wait up to ``timeout_s`` for it to exit; its exit code, or None if it still runs."""
        try:
            return self._popen().wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def signal(self, sig: int) -> None:
        """Send a signal (if it runs)."""
        if self.alive():
            self._popen().send_signal(sig)

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGTERM (after a SIGCONT: a stopped process cannot handle it), then SIGKILL after
        ``timeout_s``; returns the exit code (None: never started)."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGCONT)
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=timeout_s)
        return p.returncode


def stop_all(children: Sequence[Child], timeout_s: float = 10.0) -> dict[str, int | None]:
    """Stop children in reverse start order; returns their exit codes by name."""
    return {c.name: c.stop(timeout_s) for c in reversed(children)}


def wait_any(children: Sequence[Child], until: float | None) -> Child | None:
    """Wait until one child exits (returned) or the monotonic time ``until`` passes (None)."""
    while until is None or time.monotonic() < until:
        for c in children:
            if not c.alive():
                return c
        time.sleep(0.1)
    return None
