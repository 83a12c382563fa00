"""Pausing the kernel's DAMON memory reclaim while a loop runs.

DAMON (the kernel's Data Access MONitor) runs a kernel thread per monitor, ``kdamond.N``,
that samples page accesses over memory and, with a ``pageout`` scheme, reclaims the pages
it finds cold: hosts that hand idle guest memory back use it (this project's 2-core VM runs
one: physical-address monitoring over 1 024-8 192 regions, with a pageout scheme of up to
128 MiB and 50 ms of CPU time a second). Its work is kernel code:
on a kernel without full preemption (``preempt=none`` here, see
:func:`rabic_contract.rt.kernel_preemption`) a ``SCHED_FIFO`` thread woken on its CPU waits
until it is done. Traced with the kernel's scheduler events through a 2-minute soak
(`rabic bench soak --dashboard --record`, 2026-12-25 10:29), ``kdamond.0`` ran 5 719 times on
the emulator's CPU, 1 034 of them for over 200 µs and 137 for over 500 µs (up to 1.6 ms), and
it held that CPU for a median 342 µs between the controller's write of a command and the
robot's deadline in 91 of the 195 states the robot missed although the controller had
answered in time. Real-time hosts do not run it (tuning guides switch off this kind of
background memory work: KSM, NUMA balancing, THP defragmentation).

A loop process's real-time scope therefore pauses every running DAMON context for as long
as it runs (:class:`ReclaimPause`), where it may (root), and says so. The pause is held by a
guard process, ``python -m rabic_contract.reclaim ROOT``, so that it ends however the loop
process does: the guard pauses the contexts, reports, and waits for its standard input to
close (the loop process leaves its scope, exits, or is killed: the kernel closes the pipe),
then resumes them. It starts a session of its own and ignores SIGINT, so the terminal's
Ctrl-C or a kill of the loop's process group does not end it before the resume; SIGTERM or
SIGHUP makes it resume at once and exit. Several loop processes share the pause through
lock files (:func:`guard`): every guard holds one shared, the one that leaves last (it can
take it exclusively) resumes what any of them paused, listed in a state file beside it, so
a guard that was killed outright (SIGKILL) is made good by the next one that leaves. A
context that was paused before (by its owner) is never touched.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import signal
import subprocess
import sys
from pathlib import Path
from types import FrameType

DAMON_ROOT = Path("/sys/kernel/mm/damon/admin/kdamonds")
"""The DAMON sysfs interface: ``N/state`` (on/off, and the ``commit`` command), ``N/pid``,
``N/contexts/M/pause`` (``Y``/``N``, applied by writing ``commit`` to ``N/state``)."""

LOCK_DIR = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path("/tmp")
READY_TIMEOUT_S = 10.0


def _read(path: Path) -> str:
    try:
        return path.read_text().strip()
    except OSError:
        return ""


def running_contexts(root: Path = DAMON_ROOT) -> list[Path]:
    """The contexts of every kdamond that is ``on``, paused or not (empty: no DAMON, or
    none running)."""
    out: list[Path] = []
    with contextlib.suppress(OSError):
        for kd in sorted(root.iterdir()):
            if not kd.name.isdigit() or _read(kd / "state") != "on":
                continue
            ctxs = kd / "contexts"
            with contextlib.suppress(OSError):
                out.extend(c for c in sorted(ctxs.iterdir()) if c.name.isdigit() and (c / "pause").exists())
    return out


def kdamond_pids(proc: Path = Path("/proc")) -> list[int]:
    """Process ids of the running kdamond threads (readable by any user, unlike DAMON's
    sysfs files)."""
    pids = []
    with contextlib.suppress(OSError):
        for entry in proc.iterdir():
            if entry.name.isdigit() and _read(entry / "comm").startswith("kdamond"):
                pids.append(int(entry.name))
    return sorted(pids)


def _set_pause(contexts: list[Path], value: str) -> None:
    """Write ``value`` (Y/N) to each context's ``pause`` and commit it to its kdamond.

    Raises:
        OSError: the files cannot be written (not root).
    """
    kdamonds = []
    for ctx in contexts:
        (ctx / "pause").write_text(value)
        kd = ctx.parent.parent
        if kd not in kdamonds:
            kdamonds.append(kd)
    for kd in kdamonds:
        if _read(kd / "state") == "on":
            (kd / "state").write_text("commit")


class ReclaimPause:
    """Holds the DAMON pause through a guard process while open (see the module's doc).

    Attributes:
        present: a kdamond runs here (its contexts readable or not).
        paused: contexts this pause's guard found unpaused and paused (0: none, e.g. another
            loop process's guard holds them paused already, or refused).
        refused: why the pause was refused (``""``: it was not).
        kdamonds: process ids of the running kdamonds.
    """

    def __init__(self, *, root: Path = DAMON_ROOT, lock_dir: Path = LOCK_DIR) -> None:
        self._guard: subprocess.Popen[bytes] | None = None
        self.kdamonds = kdamond_pids()
        contexts = running_contexts(root)
        self.present = bool(contexts or self.kdamonds)
        self.paused = 0
        self.refused = ""
        if not contexts:
            if self.kdamonds:  # DAMON's sysfs files are root's alone
                self.refused = "needs root" if os.geteuid() != 0 else f"no running context under {root}"
            return
        try:
            guard = subprocess.Popen(
                [sys.executable, "-m", "rabic_contract.reclaim", str(root), str(lock_dir)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                close_fds=True,
            )
        except OSError as exc:
            self.refused = f"no guard process ({exc})"
            return
        assert guard.stdout is not None
        ready, _, _ = select.select([guard.stdout], [], [], READY_TIMEOUT_S)
        line = guard.stdout.readline().decode(errors="replace").split() if ready else []
        if line[:1] == ["paused"] and len(line) == 2 and line[1].isdigit():
            self._guard = guard
            self.paused = int(line[1])
            return
        self.refused = " ".join(line[1:]) if line[:1] == ["refused"] else "the guard did not answer"
        self._end(guard)

    @property
    def active(self) -> bool:
        """Whether this pause's guard holds the pause now."""
        return self._guard is not None and self._guard.poll() is None

    @property
    def guard_pid(self) -> int | None:
        """The guard's process id (None: no guard)."""
        return None if self._guard is None else self._guard.pid

    @staticmethod
    def _end(guard: subprocess.Popen[bytes]) -> None:
        if guard.stdin is not None:
            with contextlib.suppress(OSError):
                guard.stdin.close()
        try:
            guard.wait(timeout=READY_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            guard.terminate()  # SIGTERM: it resumes, then exits
            with contextlib.suppress(subprocess.TimeoutExpired):
                guard.wait(timeout=READY_TIMEOUT_S)
        if guard.stdout is not None:
            guard.stdout.close()

    def close(self) -> None:
        """End the pause: the guard resumes the contexts (if it leaves last) and exits."""
        if self._guard is not None:
            self._end(self._guard)
            self._guard = None


class _Resume(Exception):
    """SIGTERM or SIGHUP: resume now."""


def _on_signal(signum: int, frame: FrameType | None) -> None:
    raise _Resume


def _paused_list(state: Path) -> list[Path]:
    return [Path(p) for p in _read(state).splitlines() if p]


def _leave(holders_fd: int, state: Path) -> None:
    """Give up this guard's hold (under the update lock); if no other guard holds the pause,
    resume every context listed."""
    fcntl.flock(holders_fd, fcntl.LOCK_UN)
    try:
        fcntl.flock(holders_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return  # another guard holds the pause: it resumes when it leaves
    listed = _paused_list(state)
    with contextlib.suppress(OSError):
        _set_pause([c for c in listed if (c / "pause").exists()], "N")
    with contextlib.suppress(OSError):
        state.unlink()
    fcntl.flock(holders_fd, fcntl.LOCK_UN)


def guard(root: Path, lock_dir: Path) -> int:
    """The guard's body (``python -m rabic_contract.reclaim ROOT LOCK_DIR``).

    Two lock files: ``rabic-damon.lock``, held exclusively while a guard joins or leaves
    (so those never interleave), and ``rabic-damon-holders.lock``, held shared by every
    guard for as long as it holds the pause: a leaving guard that can take it exclusively is
    the last one."""
    with contextlib.suppress(OSError):
        os.setsid()  # not in the loop's process group: a Ctrl-C or killpg must not pre-empt the resume
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ends = {signal.SIGTERM, signal.SIGHUP}
    signal.pthread_sigmask(signal.SIG_BLOCK, ends)  # held until the pause is set up
    for sig in ends:
        signal.signal(sig, _on_signal)
    state = lock_dir / "rabic-damon-paused.txt"
    update_fd = os.open(lock_dir / "rabic-damon.lock", os.O_RDWR | os.O_CREAT, 0o600)
    holders_fd = os.open(lock_dir / "rabic-damon-holders.lock", os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(update_fd, fcntl.LOCK_EX)
        listed = _paused_list(state)
        mine = [c for c in running_contexts(root) if _read(c / "pause") == "N"]
        try:
            _set_pause(mine, "Y")  # not root: refused at the first write, nothing changed
            state.write_text("".join(f"{c}\n" for c in dict.fromkeys([*listed, *mine])))
        except OSError as exc:
            with contextlib.suppress(OSError):
                _set_pause(mine, "N")  # paused but not listed: nobody would resume them
            print(f"refused {exc.strerror or exc}", flush=True)
            _leave(holders_fd, state)
            return 0
        fcntl.flock(holders_fd, fcntl.LOCK_SH)
        fcntl.flock(update_fd, fcntl.LOCK_UN)
        try:
            print(f"paused {len(mine)}", flush=True)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, ends)  # one sent meanwhile: resume now
            while sys.stdin.buffer.read(4096):
                pass  # until the loop process closes the pipe (or dies)
        except _Resume:
            pass
        signal.pthread_sigmask(signal.SIG_BLOCK, ends)
        fcntl.flock(update_fd, fcntl.LOCK_EX)
        _leave(holders_fd, state)
    finally:
        os.close(holders_fd)
        os.close(update_fd)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m rabic_contract.reclaim ROOT LOCK_DIR``: hold the pause (module doc)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m rabic_contract.reclaim ROOT LOCK_DIR", file=sys.stderr)
        return 2
    return guard(Path(args[0]), Path(args[1]))


if __name__ == "__main__":
    sys.exit(main())
