"""Idle polling: keep a loop's CPU awake between ticks where the kernel cannot.

A CPU with nothing to run halts (``hlt``) until the next interrupt. On a virtual machine a
halted vCPU goes back to the host, and waking it for the next packet or timer costs a host
round trip and cold caches: on this project's 2-core VM (no ``cpuidle`` driver, so the 0 µs
``/dev/cpu_dma_latency`` request changes nothing) the controller's step took 2-3x its hot
time after each 1 ms idle gap, and the bare Zenoh ping-pong ran at p50 285-300 µs with the
CPUs halting between messages against 200-225 µs with them polling (``rabic bench loop``,
A/B in the same minutes). Real-time Linux setups get the same effect with ``idle=poll`` or
the PM-QoS request where a ``cpuidle`` driver honours it; here a process does it: one
spinning process per loop CPU at ``SCHED_IDLE``, the lowest policy there is, so any other
thread, at any priority, takes the CPU from it at once. It costs the CPU's power, not its
time: ``top`` shows it busy, other processes see it free.

``python -m rabic_contract.idle_poll CPU PARENT_PID`` is one poller: it pins itself to CPU,
takes ``SCHED_IDLE``, dies with its parent (``PR_SET_PDEATHSIG``) and exits at once when
another poller already holds the CPU's lock file (two loop processes on one CPU share it).
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import os
import signal
import subprocess
import sys
from pathlib import Path

LOCK_DIR = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path("/tmp")
PR_SET_PDEATHSIG = 1


def cpus_halt_when_idle() -> bool:
    """Whether an idle CPU here halts with no way to ask it to poll instead: no ``cpuidle``
    driver (typical of VMs), so the CPU latency request has no effect."""
    driver = Path("/sys/devices/system/cpu/cpuidle/current_driver")
    try:
        return driver.read_text().strip() in ("", "none")
    except OSError:
        return True


class IdlePoller:
    """Holds one poller process per CPU in ``cpus`` while open (see the module's doc).

    Attributes:
        cpus: the CPUs polled by this poller's children (another process's poller may hold
            some of them instead; the CPU is polled either way).
    """

    def __init__(self, cpus: set[int] | frozenset[int]) -> None:
        self.cpus = frozenset(cpus)
        self._children: list[subprocess.Popen[bytes]] = []
        for cpu in sorted(self.cpus):
            with contextlib.suppress(OSError):
                self._children.append(
                    subprocess.Popen(
                        [sys.executable, "-m", "rabic_contract.idle_poll", str(cpu), str(os.getpid())],
                        stdin=subprocess.DEVNULL,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                        close_fds=True,
                    )
                )

    @property
    def pids(self) -> list[int]:
        """Process ids of the pollers still running."""
        return [c.pid for c in self._children if c.poll() is None]

    def close(self) -> None:
        """Stop the pollers (they also die with this process)."""
        for c in self._children:
            if c.poll() is None:
                c.kill()
        for c in self._children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.wait(timeout=2.0)
        self._children.clear()


def _lowest_share() -> None:
    """SCHED_IDLE is the lowest weight only among the tasks of one scheduling group. With
    autogroups on (``/proc/sys/kernel/sched_autogroup_enabled``, the default of most
    distributions) every session is its own group, and the fair scheduler shares a CPU
    between groups first: a poller alone in its group took as much CPU as the recorder's
    whole group (21 % each, measured in a soak, the recorder falling behind). So the poller
    starts a session of its own and gives that group the weight of nice 19 (15 against
    1024): a contended CPU leaves it ~1.5 %."""
    with contextlib.suppress(OSError):
        os.setsid()
    with contextlib.suppress(OSError):
        Path("/proc/self/autogroup").write_text("19")
    with contextlib.suppress(OSError):
        os.nice(19)


def _poll(cpu: int, parent: int) -> int:
    """Spin on ``cpu`` at SCHED_IDLE until the parent dies; 0 at once if the CPU is taken."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:
        return 0  # the parent died before the death signal was armed
    _lowest_share()
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    try:
        fd = os.open(LOCK_DIR / f"rabic-idle-poll-cpu{cpu}.lock", os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        fd = -1  # another user's lock file: poll anyway (two pollers cost nothing more)
    if fd >= 0:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # held until this process ends
        except OSError:
            return 0  # another loop process polls this CPU already
    while True:
        pass


def main(argv: list[str] | None = None) -> int:
    """``python -m rabic_contract.idle_poll CPU PARENT_PID``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m rabic_contract.idle_poll CPU PARENT_PID", file=sys.stderr)
        return 2
    return _poll(int(args[0]), int(args[1]))


if __name__ == "__main__":
    sys.exit(main())
