"""The robot-side control loop: one loop for real time and lock-step.

Real time: the emulator owns a 1 kHz clock with absolute deadlines ``t0 + k·period``. At
each tick it publishes state ``k`` and waits for the command answering it until the
deadline (period minus ``margin_ns``, the time the next physics step needs). A command in
time is applied for the next period; otherwise the last torque is reused (FCI semantics)
and the miss counted; 20 consecutive misses trip the communication reflex (safe stop,
held until ``recover``). Lock-step: the same loop with no deadline: it waits for each
command, so a run over Zenoh is deterministic.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rabic_contract.clock import wait_until
from rabic_contract.messages import REFLEX_ESTOP, HealthMsg
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import (
    MODE_ESTOP,
    MODE_IDLE,
    MODE_MOVE,
    MODE_REFLEX,
    RobotBackend,
    RobotState,
)
from rabic_contract.rt import CpuLatencyRequest, lock_memory, make_process_realtime, pin_process
from robot_runtime.endpoint import RobotEndpoint, Stopped

log = logging.getLogger("rabic.robot")

TickHook = Callable[[int, RobotState], None]
"""Called with (seq, state) just before state ``seq`` is published."""


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """How the robot loop runs.

    Attributes:
        realtime: paced with deadlines (True) or lock-step (False).
        steps: stop after this many commands (None: until stopped).
        margin_ns: the command deadline is ``period − margin_ns`` after the state [ns].
        spin_ns: busy-wait this long before each tick instead of sleeping [ns].
        health_every: publish health every this many ticks (100 = 10 Hz).
        rt: SCHED_FIFO for the loop thread and locked memory, where permitted.
        rt_cpus: pin the loop thread to these CPUs (empty: no pinning).
    """

    realtime: bool = True
    steps: int | None = None
    margin_ns: int = 100_000
    spin_ns: int = 100_000
    health_every: int = 100
    rt: bool = False
    rt_cpus: frozenset[int] = frozenset()


def lower_timer_slack() -> None:
    """Ask Linux for 1 µs timer slack (default 50 µs), so short sleeps end on time."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6").prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK


class RobotLoop:
    """Runs a :class:`RobotBackend` behind a :class:`RobotEndpoint`."""

    def __init__(
        self,
        backend: RobotBackend,
        endpoint: RobotEndpoint,
        cfg: LoopConfig,
        *,
        on_restart: Callable[[], None] | None = None,
        on_tick: TickHook | None = None,
    ) -> None:
        self.backend = backend
        self.endpoint = endpoint
        self.cfg = cfg
        self.on_restart = on_restart
        self.on_tick = on_tick
        self.seq = 0
        self.estop = False
        self.stopped = False
        self.last_health: HealthMsg | None = None
        self.handled = 0
        self.driven = False  # the lease holder has sent its first valid command
        self.overruns = 0
        self.skipped_ticks = 0
        self._rlog = RateLimitedLog(log, period_s=5.0)
        self._last_tau = np.zeros(backend.meta.dof)
        self._zero = np.zeros(backend.meta.dof)

    @property
    def mode(self) -> str:
        """The robot mode now."""
        if self.estop:
            return MODE_ESTOP
        if self.endpoint.monitor.reflex:
            return MODE_REFLEX
        return MODE_MOVE if self.driven and self.endpoint.lease.holder else MODE_IDLE

    def stop(self) -> None:
        """Ask the loop to end (from another thread or a signal handler)."""
        self.stopped = True
        self.endpoint.stop()

    def _controls(self, tick: int) -> None:
        estop, recover, restart = self.endpoint.flags.take()
        mon = self.endpoint.monitor
        if estop and not self.estop:
            self.estop = True
            mon.trip(REFLEX_ESTOP, tick)
            log.warning("e-stop at tick %d: safe stop until recover", tick)
        if recover and (self.estop or mon.reflex):
            self.estop = False
            mon.recover()
            self.driven = False  # idle until the holder's next valid command
            self._last_tau[:] = 0.0
            log.info("recovered at tick %d", tick)
        if restart:
            if self.on_restart is not None:
                self.on_restart()
            mon.reset()
            self.estop = False
            self._last_tau[:] = 0.0
            log.info("scenario restarted")

    def _wait(self, seq: int, state: RobotState, t_send: int, deadline_ns: int) -> bool | None:
        """Wait for the command answering state ``seq``; updates the deadline statistics.

        Real time: until ``deadline_ns``, then a miss (last torque reused). Lock-step: no
        deadline; the state is re-sent every 100 ms until a command comes (a controller
        that subscribed late still gets it). Returns True on a command, False on a miss,
        None when stopped.
        """
        ep, mon = self.endpoint, self.endpoint.monitor
        while True:
            limit = deadline_ns if self.cfg.realtime else time.monotonic_ns() + 100_000_000
            try:
                got = ep.wait_command(seq, limit, close=self.cfg.realtime)
            except Stopped:
                return None
            if got is not None:
                tau, t_rx = got
                if self.driven:
                    mon.hit(t_rx - t_send)
                self.driven = True
                self._last_tau[:] = tau
                self.handled += 1
                return True
            if self.cfg.realtime:
                break
            t_send = ep.publish_state(state, seq)
        if not self.driven:
            return False  # idle: the holder has not started yet, nothing is counted
        if mon.miss(state.tick):
            log.error(
                "reflex: %d consecutive missed commands at tick %d "
                "(communication_constraints_violation); send recover",
                mon.consecutive_misses,
                state.tick,
            )
        return False

    def run(self) -> int:
        """Run until stopped or ``steps`` commands; returns the number of commands handled."""
        cfg = self.cfg
        ep, mon, backend = self.endpoint, self.endpoint.monitor, self.backend
        period = backend.meta.period_ns
        realtime = cfg.realtime
        lower_timer_slack()
        latency = None
        if cfg.rt:
            if cfg.rt_cpus:
                pin_process(set(cfg.rt_cpus))
            latency = CpuLatencyRequest()
            n = make_process_realtime()
            locked = lock_memory()
            log.info(
                "real time: SCHED_FIFO on %d threads, memory locked: %s, 0 µs CPU latency: %s, CPUs %s",
                n,
                locked,
                latency.active,
                sorted(cfg.rt_cpus) or "any",
            )
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(1e-4)  # the command thread must not wait 5 ms for the GIL
        state = backend.state()
        t_next = time.monotonic_ns()
        self.handled = 0
        try:
            while not self.stopped and (cfg.steps is None or self.handled < cfg.steps):
                seq = self.seq
                if realtime:
                    mon.add_jitter(wait_until(t_next, cfg.spin_ns))
                state.mode = self.mode
                state.reflex = mon.reflex
                state.success_rate = mon.success_rate
                if self.on_tick is not None:
                    self.on_tick(seq, state)
                mode = state.mode
                safe_stop = mode in (MODE_ESTOP, MODE_REFLEX)  # nothing applied, nothing counted
                unheld = mode == MODE_IDLE and realtime and not ep.lease.holder  # nobody drives
                # quiet from the start: a late command for an older state arriving between
                # the publication and close_window is not counted as stale in a safe stop
                t_send = ep.publish_state(state, seq, quiet=safe_stop or unheld)
                tau: np.ndarray | None = None
                if safe_stop:
                    ep.close_window(seq, quiet=True)
                elif unheld:
                    ep.close_window(seq, quiet=True)  # hold under gravity compensation
                    tau = self._zero
                else:
                    got = self._wait(seq, state, t_send, t_next + period - cfg.margin_ns)
                    if got is None and self.stopped:
                        break
                    tau = self._last_tau
                self._controls(state.tick)
                state = backend.brake() if tau is None or self.estop or mon.reflex else backend.step(tau)
                self.seq = seq + 1
                t_next += period
                if realtime:
                    behind = time.monotonic_ns() - t_next
                    if behind > period:  # frozen (e.g. SIGSTOP): skip, do not burst
                        mon.add_jitter(behind)  # the lateness the skip hides from the next tick
                        skipped = behind // period
                        t_next += skipped * period
                        self.overruns += 1
                        self.skipped_ticks += skipped
                        self._rlog.warning("overrun", "robot loop %d ticks behind: skipped", skipped)
                if not ep.lease.holder:
                    self.driven = False
                if seq % cfg.health_every == 0:
                    if ep.lease.expire(time.monotonic_ns()):
                        log.warning("lease lapsed: no command for %.1f s", ep.lease.timeout_ns * 1e-9)
                    self.last_health = ep.health(state.tick, self.mode)
                    ep.publish_health(self.last_health)
        finally:
            sys.setswitchinterval(old_switch)
            if latency is not None:
                latency.close()
        return self.handled
