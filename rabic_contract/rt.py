"""Real-time settings where permitted: SCHED_FIFO, CPU affinity, locked memory, a 0 µs
CPU wake-up latency request, 1 µs timer slack. Each falls back with a clear warning where
it is not permitted.

A loop process holds them with :class:`RealtimeScope` (``with RealtimeScope(cfg, "robot
loop"):``), which applies the settings of a :class:`RealtimeConfig` and releases the
latency request at the end.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import logging
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

from rabic_contract.errors import ParameterError
from rabic_contract.idle_poll import IdlePoller, cpus_halt_when_idle
from rabic_contract.reclaim import ReclaimPause

log = logging.getLogger("rabic.rt")

LOOP_PRIORITY_STEP = 10
"""The loop thread of a scope entered with ``loop_thread=True`` runs this much above the
process's other threads. Measured on this 2-core VM (robot loop, everything on one CPU at
SCHED_FIFO 50): the loop thread woke 106 µs (p50) after Zenoh's receiving thread had handed
it the command, because at equal priority it waits until that thread has finished its own
work and blocks; one step above, the hand-off preempts it at once."""

MCL_CURRENT = 1
MCL_FUTURE = 2

THREAD_STACK_BYTES = 1 << 20
"""Stack of the Python threads a real-time scope starts (and of later ones, until it ends).
With memory locked (``MCL_FUTURE``) every new thread's stack is populated and locked in
full, and glibc keeps it after the thread ends: at the default 8 MiB (``ulimit -s``) the
controller's one re-claim thread after a reflex added 8.7 MB of RSS in a 30-minute soak.
1 MiB is far more than a Python thread here needs (Python-to-Python calls use no C stack)."""


def lock_memory(*, quiet: bool = False) -> bool:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop later (``quiet``: no
    warning when refused)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:
        if not quiet:
            log.warning("real time: no libc, memory not locked")
        return False
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        if not quiet:
            log.warning("real time: mlockall failed (%s); memory not locked", os.strerror(err))
        return False
    return True


def unlock_memory() -> None:
    """munlockall(): undo :func:`lock_memory`."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).munlockall()


def pin_process(cpus: set[int], *, quiet: bool = False) -> bool:
    """Pin every thread of this process to ``cpus`` (threads started later inherit it)."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
        for tid in tids:
            os.sched_setaffinity(tid, cpus)
    except OSError as exc:
        if not quiet:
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

    def __init__(self, *, quiet: bool = False) -> None:
        self._fd: int | None = None
        try:
            fd = os.open(self.PATH, os.O_WRONLY)
            os.write(fd, (0).to_bytes(4, "little", signed=True))
            self._fd = fd
        except OSError as exc:
            if not quiet:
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


def freeze_heap() -> None:
    """Collect once, then move every object alive into the collector's permanent generation
    (``gc.freeze``): a later collection walks only what was allocated after this. A loop
    process holds ~100 000 tracked objects after its imports (Zenoh, MuJoCo, numpy); a full
    collection of them took 16 ms (one in a 20 s loop run, measured on this 2-core VM: 16
    periods without a tick), and after the freeze a collection costs microseconds. The 1 kHz path
    itself allocates no lasting containers, so nothing is collected in steady state."""
    gc.collect()
    gc.freeze()


PREEMPT_FILE = Path("/sys/kernel/debug/sched/preempt")
"""A ``PREEMPT_DYNAMIC`` kernel's current preemption model, the active one in parentheses
(``none voluntary (full) lazy``); root can write another there. Needs debugfs."""


def kernel_preemption(
    *, preempt_file: Path = PREEMPT_FILE, cmdline: Path = Path("/proc/cmdline"), version: str | None = None
) -> str:
    """The running kernel's preemption model: ``rt`` (``PREEMPT_RT``), ``full``, ``lazy``,
    ``voluntary``, ``none``, or ``""`` when it cannot be told.

    It bounds what real-time priority can do. Under ``none`` or ``voluntary`` a
    ``SCHED_FIFO`` thread that is woken while another task runs kernel code on its CPU
    waits until that task returns to user space or passes a preemption point: a loop's
    wake-up then comes late by whatever the kernel was doing for a browser or a recorder
    (page-cache copies, memory unmapping), which no priority changes: only keeping that
    work off the loops' CPUs does (a machine with CPUs to spare for it). This
    project's 2-core VM boots with ``preempt=none`` on its command line (its debugfs file
    is not readable from inside), and the robot counted about half of a soak's misses on
    commands the controller had sent in time (`rabic inspect`).

    Sources, first that answers: ``preempt_file`` (what is active now), ``preempt=`` on the
    kernel's ``cmdline`` (a ``PREEMPT_DYNAMIC`` kernel's choice at boot), the kernel's
    ``version`` string (``PREEMPT_RT``; ``PREEMPT`` alone: full).
    """
    with contextlib.suppress(OSError):
        text = preempt_file.read_text()
        start, end = text.find("("), text.find(")")
        if 0 <= start < end:
            return text[start + 1 : end].strip()
    version = os.uname().version if version is None else version
    if "PREEMPT_RT" in version:
        return "rt"
    with contextlib.suppress(OSError):
        for word in cmdline.read_text().split():
            if word.startswith("preempt="):
                return word.split("=", 1)[1]
    if "PREEMPT" in version.split():
        return "full"  # built fully preemptible (not PREEMPT_DYNAMIC)
    return ""  # a PREEMPT_DYNAMIC kernel's built-in default, or a kernel that does not say


def lower_timer_slack() -> None:
    """Ask Linux for 1 µs timer slack (default 50 µs), so short sleeps end on time."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6").prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """The real-time settings of a loop process.

    Every loop process runs with it unless told ``--no-rt``: a loop at normal priority on a
    small machine misses deadlines as soon as something else wants the CPUs (a browser
    rendering the dashboard in software took ~1.5 cores and tripped the communication reflex
    within 2 s in the measurements of README's "The HIL runtime"). The dataclass default is
    off (a library user or a test opts in); the commands' default is on.

    Attributes:
        enabled: apply them (SCHED_FIFO on every thread, Zenoh's later ones included,
            locked memory, the 0 µs CPU latency request, the kernel's DAMON reclaim paused);
            False: normal scheduling.
        cpus: pin every thread of the process to these CPUs (empty: no pinning).
        priority: SCHED_FIFO priority, 1..99.
        idle_poll: where idle CPUs halt and cannot be asked to poll (no ``cpuidle``
            driver, e.g. a VM), keep the pinned CPUs polling between ticks
            (:mod:`rabic_contract.idle_poll`); only with ``cpus``.
    """

    enabled: bool = False
    cpus: frozenset[int] = field(default_factory=frozenset)
    priority: int = 50
    idle_poll: bool = True

    def __post_init__(self) -> None:
        if not 1 <= self.priority <= 99:
            raise ParameterError("priority", f"got {self.priority}", "1..99 (SCHED_FIFO)")


class RealtimeScope:
    """Holds a loop process's real-time settings from ``__enter__`` to ``__exit__``.

    Entering lowers the timer slack and freezes the heap (:func:`freeze_heap`), always, and,
    if ``cfg.enabled``, pins the process, holds the 0 µs CPU latency request, pauses the
    kernel's DAMON reclaim where it runs (:class:`~rabic_contract.reclaim.ReclaimPause`),
    puts every thread in SCHED_FIFO, gives new Python threads a :data:`THREAD_STACK_BYTES`
    stack and locks memory.
    Threads started later (Zenoh starts some lazily, e.g. on the first query) are put in
    SCHED_FIFO too: a watcher thread re-scans ``/proc/self/task`` every ``rescan_s``. One
    line is logged: what was applied, or (a warning) what was refused and what that costs.
    Leaving stops the watcher, puts the threads it changed back to their old policy and CPUs,
    unlocks memory, releases the latency request and ends the DAMON pause, so a process
    that runs a loop in a scope (a test, a benchmark) is what it was afterwards and its
    later children inherit nothing.

    Attributes:
        threads: threads put in SCHED_FIFO so far (0 where refused or not enabled).
        locked: memory locked.
        refused: what the system refused (empty: everything applied).
    """

    def __init__(
        self,
        cfg: RealtimeConfig,
        role: str,
        logger: logging.Logger | None = None,
        *,
        rescan_s: float = 0.5,
        loop_thread: bool = False,
    ) -> None:
        self.cfg = cfg
        # the thread entering the scope runs the loop: one priority step above the others
        self._caller = threading.get_native_id() if loop_thread else 0
        self.role = role
        self._log = logger or log
        self._latency: CpuLatencyRequest | None = None
        self._reclaim: ReclaimPause | None = None
        self._poller: IdlePoller | None = None
        self._rescan_s = rescan_s
        self._stop = threading.Event()
        self._watcher: threading.Thread | None = None
        self._done: dict[int, tuple[int, int]] = {}  # tid -> (old policy, old priority)
        self._old_affinity: set[int] | None = None
        self._old_stack: int | None = None
        self.threads = 0
        self.locked = False
        self.refused: list[str] = []

    @property
    def idle_polling(self) -> bool:
        """Whether pollers keep the pinned CPUs awake (:mod:`rabic_contract.idle_poll`)."""
        return self._poller is not None

    @property
    def poller_pids(self) -> list[int]:
        """Process ids of this scope's idle pollers still running."""
        return [] if self._poller is None else self._poller.pids

    @property
    def reclaim_paused(self) -> bool:
        """Whether this scope holds the kernel's DAMON reclaim paused
        (:mod:`rabic_contract.reclaim`)."""
        return self._reclaim is not None and self._reclaim.active

    @property
    def latency(self) -> bool:
        """Whether the 0 µs CPU latency request is held."""
        return self._latency is not None and self._latency.active

    def __enter__(self) -> RealtimeScope:
        lower_timer_slack()
        freeze_heap()
        cfg = self.cfg
        if not cfg.enabled:
            _normal_policy()  # not what a parent at SCHED_FIFO passed on: normal scheduling
            return self
        if cfg.cpus:
            self._old_affinity = os.sched_getaffinity(0)
            if not pin_process(set(cfg.cpus), quiet=True):
                self.refused.append(f"pinning to CPUs {sorted(cfg.cpus)}")
        self._latency = CpuLatencyRequest(quiet=True)
        if not self._latency.active:
            self.refused.append("the 0 µs CPU latency request (/dev/cpu_dma_latency)")
        self._reclaim = ReclaimPause()
        if self._reclaim.refused:
            self.refused.append(
                f"pausing the kernel's DAMON reclaim ({self._reclaim.refused}; its kdamond's kernel "
                "work holds up a real-time thread on its CPU, measured up to 1.6 ms at a time)"
            )
        if cfg.idle_poll and cfg.cpus and cpus_halt_when_idle():
            self._poller = IdlePoller(cfg.cpus)  # before SCHED_FIFO: the pollers are forked normal
        self._old_stack = threading.stack_size(THREAD_STACK_BYTES)  # before the watcher starts
        if self._fifo_new_threads() == 0 and not self._done:
            self.refused.append("SCHED_FIFO (needs root or CAP_SYS_NICE)")
        else:
            self._watcher = threading.Thread(target=self._watch, name="rt-watch", daemon=True)
            self._watcher.start()
        self.locked = lock_memory(quiet=True)
        if not self.locked:
            self.refused.append("locked memory (mlockall; raise RLIMIT_MEMLOCK)")
        preemption = kernel_preemption()
        kernel = (
            f"; the kernel's preemption is {preemption!r}: a woken real-time thread waits while "
            "another task runs kernel code on its CPU (boot with preempt=full, or PREEMPT_RT)"
            if preemption in ("none", "voluntary")
            else ""
        )
        if self.refused:
            self._log.warning(
                "%s real time: refused %s; running without them, a loaded machine (e.g. a browser "
                "on the dashboard) can make it miss deadlines and trip the communication reflex "
                "(--no-rt: normal scheduling, without this warning)%s",
                self.role,
                ", ".join(self.refused),
                kernel,
            )
        else:
            self._log.info(
                "%s real time: SCHED_FIFO %d on %d threads (new ones too), memory locked, "
                "0 µs CPU latency, CPUs %s%s%s%s",
                self.role,
                cfg.priority,
                self.threads,
                sorted(cfg.cpus) or "any",
                ", idle polling" if self.idle_polling else "",
                ", DAMON reclaim paused" if self.reclaim_paused else "",
                kernel,
            )
        return self

    def _fifo_new_threads(self) -> int:
        """SCHED_FIFO for the threads not handled yet; returns how many were changed now."""
        changed = 0
        for tid in _thread_ids():
            if tid in self._done:
                continue
            try:
                old = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                prio = self.cfg.priority + (LOOP_PRIORITY_STEP if tid == self._caller else 0)
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(min(prio, 99)))
            except (OSError, AttributeError):
                continue  # refused, or the thread ended meanwhile
            self._done[tid] = old
            changed += 1
        self.threads += changed
        return changed

    def _watch(self) -> None:
        while not self._stop.wait(self._rescan_s):
            self._fifo_new_threads()

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._stop.set()
        if self._watcher is not None:
            self._watcher.join(timeout=2.0)
            self._watcher = None
        for tid, (policy, priority) in self._done.items():
            with contextlib.suppress(OSError):  # the thread may have ended
                os.sched_setscheduler(tid, policy, os.sched_param(priority))
        self._done.clear()
        if self._old_stack is not None:
            threading.stack_size(self._old_stack)
            self._old_stack = None
        if self._old_affinity is not None:
            pin_process(self._old_affinity, quiet=True)
            self._old_affinity = None
        if self.locked:
            unlock_memory()
            self.locked = False
        if self._latency is not None:
            self._latency.close()
            self._latency = None
        if self._reclaim is not None:
            self._reclaim.close()
            self._reclaim = None
        if self._poller is not None:
            self._poller.close()
            self._poller = None


def _normal_policy() -> None:
    """Every thread of this process at SCHED_OTHER (a child inherits its parent's policy)."""
    for tid in _thread_ids():
        with contextlib.suppress(OSError, AttributeError):
            if os.sched_getscheduler(tid) in (os.SCHED_FIFO, os.SCHED_RR):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))


def _thread_ids() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []


def add_rt_switch(parser: argparse.ArgumentParser, help_text: str) -> None:
    """``--no-rt`` (``--rt``, the default, is accepted too) and ``--no-idle-poll`` for a
    command that starts loop processes and chooses their CPUs itself (`rabic up`, the loop
    benchmarks); ``help_text`` says what the default does."""
    parser.add_argument("--rt", dest="rt", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument(
        "--no-rt",
        dest="rt",
        action="store_false",
        help=f"normal scheduling (the default: {help_text}, where permitted)",
    )
    parser.set_defaults(rt=True)
    parser.add_argument(
        "--no-idle-poll",
        dest="idle_poll",
        action="store_false",
        help="let the loops' pinned CPUs halt between ticks (the default with real time where idle "
        "CPUs cannot be told to poll, e.g. a VM: a SCHED_IDLE poller per CPU)",
    )


def add_rt_arguments(parser: argparse.ArgumentParser) -> None:
    """``--rt`` (the default: real time where permitted), ``--no-rt``, ``--cpus`` and
    ``--no-idle-poll``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--no-rt",
        dest="rt",
        action="store_false",
        help="normal scheduling (the default is real time where permitted)",
    )
    group.add_argument(
        "--rt",
        dest="rt",
        action="store_true",
        help="SCHED_FIFO on every thread, locked memory, 0 µs CPU latency (the default)",
    )
    parser.set_defaults(rt=True)
    parser.add_argument("--cpus", help="pin the process to these CPUs (e.g. 1 or 0,1)")
    parser.add_argument(
        "--no-idle-poll",
        dest="idle_poll",
        action="store_false",
        help="let the pinned CPUs halt between ticks (default with --rt and --cpus where idle "
        "CPUs cannot be told to poll, e.g. a VM: a SCHED_IDLE poller per CPU)",
    )


def rt_from_args(ns: argparse.Namespace, priority: int = 50) -> RealtimeConfig:
    """The :class:`RealtimeConfig` the options ask for.

    Raises:
        ParameterError: ``--cpus`` is not a list of CPU numbers.
    """
    return RealtimeConfig(
        enabled=bool(ns.rt),
        cpus=parse_cpus(ns.cpus),
        priority=priority,
        idle_poll=bool(getattr(ns, "idle_poll", True)),
    )
