"""Real-time settings where permitted: SCHED_FIFO for the calling thread, CPU affinity,
locked memory. Each falls back with a clear warning where it is not permitted."""

from __future__ import annotations

import ctypes
import logging
import os

from rabic_contract.errors import ParameterError

log = logging.getLogger("rabic.rt")

MCL_CURRENT = 1
MCL_FUTURE = 2


def lock_memory() -> bool:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop later."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:
        log.warning("real time: no libc, memory not locked")
        return False
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        log.warning("real time: mlockall failed (%s); memory not locked", os.strerror(err))
        return False
    return True


def pin_process(cpus: set[int]) -> bool:
    """Pin every thread of this process to ``cpus``."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
        for tid in tids:
            os.sched_setaffinity(tid, cpus)
    except OSError as exc:
        log.warning("real time: cannot pin to CPUs %s (%s)", sorted(cpus), exc)
        return False
    return True


def make_thread_realtime(priority: int = 80, cpus: set[int] | None = None) -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread only (Zenoh's own threads keep
    the normal policy, so a busy loop cannot starve them), and pin it to ``cpus``."""
    ok = True
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
        except OSError as exc:
            log.warning("real time: cannot pin to CPUs %s (%s)", sorted(cpus), exc)
            ok = False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.warning(
            "real time: SCHED_FIFO refused (%s): needs root or CAP_SYS_NICE; running at normal priority",
            exc,
        )
        ok = False
    return ok


def make_process_realtime(priority: int = 50) -> int:
    """SCHED_FIFO at ``priority`` for every thread of this process, Zenoh's own included,
    so a woken receive thread preempts ordinary processes at once instead of waiting for
    the fair scheduler. No thread of ours busy-waits without yielding, so none starves the
    others. Returns the number of threads changed (0 where not permitted, with a warning).
    """
    changed = 0
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            changed += 1
        except (OSError, AttributeError) as exc:
            if changed == 0:
                log.warning(
                    "real time: SCHED_FIFO refused (%s): needs root or CAP_SYS_NICE; running "
                    "at normal priority",
                    exc,
                )
                return 0
    return changed


class CpuLatencyRequest:
    """Holds a PM-QoS request of 0 µs CPU wake-up latency (``/dev/cpu_dma_latency``) while
    open: idle CPUs poll instead of halting, so a thread woken by a packet runs within
    microseconds rather than after a C-state exit (on a VM: a host round trip of 50-200 µs).
    Costs power; released by :meth:`close` or at process exit."""

    PATH = "/dev/cpu_dma_latency"

    def __init__(self) -> None:
        self._fd: int | None = None
        try:
            fd = os.open(self.PATH, os.O_WRONLY)
            os.write(fd, (0).to_bytes(4, "little", signed=True))
            self._fd = fd
        except OSError as exc:
            log.warning("real time: cannot request 0 µs CPU latency via %s (%s)", self.PATH, exc)

    @property
    def active(self) -> bool:
        """Whether the request is held."""
        return self._fd is not None

    def close(self) -> None:
        """Release the request."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def parse_cpus(text: str | None) -> frozenset[int]:
    """``"0,1"`` → ``{0, 1}`` (the ``--cpus`` option); empty → no pinning.

    Raises:
        ParameterError: not comma-separated integers.
    """
    if not text:
        return frozenset()
    try:
        return frozenset(int(c) for c in text.split(","))
    except ValueError:
        raise ParameterError("cpus", f"got {text!r}", "comma-separated CPU numbers, e.g. 1 or 0,1") from None
