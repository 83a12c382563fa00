"""The robot-side control loop: one loop for real time and lock-step.

Real time: the emulator owns a 1 kHz clock with absolute ticks ``t0 + k·period``. At each
tick it publishes state ``k`` and waits for the command answering it until the deadline,
period minus ``margin_ns`` (the time the next physics step needs) after the state's
publication: the emulator's own stepping never counts against the controller. A command in
time is applied for the next period; otherwise the last torque is reused (FCI semantics)
and the miss counted; 20 consecutive misses trip the communication reflex (safe stop,
held until ``recover``). Lock-step: the same loop with no deadline: it waits for each
command, so a run over Zenoh is deterministic.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rabic_contract.clock import wait_until
from rabic_contract.messages import HealthMsg
from rabic_contract.ratelog import RateLimitedLog
from rabic_contract.robot import MODE_IDLE, RobotBackend, RobotState
from rabic_contract.rt import RealtimeConfig, RealtimeScope
from robot_runtime.endpoint import RobotEndpoint, Stopped
from robot_runtime.safety import SafeStop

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
        rt: the process's real-time settings (SCHED_FIFO, pinning, locked memory).
    """

    realtime: bool = True
    steps: int | None = None
    margin_ns: int = 100_000
    spin_ns: int = 100_000
    health_every: int = 100
    rt: RealtimeConfig = field(default_factory=RealtimeConfig)


class RobotLoop:
    """Runs a :class:`RobotBackend` behind a :class:`RobotEndpoint`.

    Attributes:
        seq: seq of the next state published.
        handled: commands applied.
        driven: the lease holder has sent its first valid command (idle before).
        overruns, skipped_ticks: times the loop fell a whole period behind (e.g. frozen by
            SIGSTOP), and the ticks it skipped then.
        last_health: the last health message published.
    """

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
        self.safety = SafeStop(endpoint)
        self.seq = 0
        self.stopped = False
        self.last_health: HealthMsg | None = None
        self.handled = 0
        self.driven = False
        self.overruns = 0
        self.skipped_ticks = 0
        self._rlog = RateLimitedLog(log, period_s=5.0)
        self._last_tau = np.zeros(backend.meta.dof)
        self._zero = np.zeros(backend.meta.dof)
        self._t_next = 0
        self._period_ns = backend.meta.period_ns

    @property
    def mode(self) -> str:
        """The robot mode now."""
        return self.safety.mode(self.driven and bool(self.endpoint.lease.holder))

    def stop(self) -> None:
        """Ask the loop to end (from another thread or a signal handler)."""
        self.stopped = True
        self.endpoint.stop()

    def run(self) -> int:
        """Run until stopped or ``steps`` commands; returns the number of commands handled."""
        cfg = self.cfg
        old_switch = sys.getswitchinterval()
        with RealtimeScope(cfg.rt, "robot loop", log, loop_thread=True):
            sys.setswitchinterval(1e-4)  # the command thread must not wait 5 ms for the GIL
            state = self.backend.state()
            self._t_next = time.monotonic_ns()
            self.handled = 0
            try:
                while not self.stopped and (cfg.steps is None or self.handled < cfg.steps):
                    state = self._tick(state)
            except Stopped:
                pass  # stopped while waiting for a command
            finally:
                sys.setswitchinterval(old_switch)
        return self.handled

    def _tick(self, state: RobotState) -> RobotState:
        """One period: publish state ``seq``, get its torque, apply it; returns the new state.

        Raises:
            Stopped: :meth:`stop` was called while waiting for the command.
        """
        cfg, ep, mon = self.cfg, self.endpoint, self.endpoint.monitor
        seq = self.seq
        if cfg.realtime:
            mon.add_jitter(wait_until(self._t_next, cfg.spin_ns))
        self._label(state)
        if self.on_tick is not None:
            self.on_tick(seq, state)
        tau = self._torque(seq, state)
        self._controls(state.tick)
        state = self.backend.brake() if tau is None or self.safety.active else self.backend.step(tau)
        self.seq = seq + 1
        self._advance_clock()
        if not ep.lease.holder:
            self.driven = False
        if seq % cfg.health_every == 0:
            self.last_health = self.safety.publish_health(state.tick, self.mode)
        return state

    def _label(self, state: RobotState) -> None:
        """The mode, reflex and success-rate fields of the state about to be published."""
        mon = self.endpoint.monitor
        state.mode = self.mode
        state.reflex = mon.reflex
        state.success_rate = mon.success_rate

    def _torque(self, seq: int, state: RobotState) -> np.ndarray | None:
        """Publish state ``seq`` and return the torque for the next period.

        In the safe stop nothing is applied or counted (None: brake); with nobody holding
        the lease (real time) the robot holds itself under gravity compensation (zero);
        else the command answering the state, or the last torque on a miss.

        Raises:
            Stopped: :meth:`stop` was called while waiting.
        """
        cfg, ep = self.cfg, self.endpoint
        safe_stop = self.safety.active
        unheld = state.mode == MODE_IDLE and cfg.realtime and not ep.lease.holder
        # quiet from the start: a late command for an older state arriving between the
        # publication and close_window is not counted as stale in a safe stop
        t_send = ep.publish_state(state, seq, quiet=safe_stop or unheld)
        if safe_stop:
            ep.close_window(seq, quiet=True)
            return None
        if unheld:
            ep.close_window(seq, quiet=True)
            return self._zero
        # from the state's publication, not from the tick: the time this emulator took to
        # step and publish (the real robot publishes at its tick) is not the controller's
        deadline = t_send + self._period_ns - cfg.margin_ns
        if self._wait(seq, state, t_send, deadline) is None and self.stopped:
            raise Stopped("stop requested")
        return self._last_tau

    def _advance_clock(self) -> None:
        """Next tick on the absolute grid; a loop frozen for a period or more (e.g. SIGSTOP)
        skips the ticks it missed instead of bursting through them."""
        period = self._period_ns
        self._t_next += period
        if not self.cfg.realtime:
            return
        behind = time.monotonic_ns() - self._t_next
        if behind > period:
            self.endpoint.monitor.add_jitter(behind)  # the lateness the skip hides from the next tick
            skipped = behind // period
            self._t_next += skipped * period
            self.overruns += 1
            self.skipped_ticks += skipped
            self._rlog.warning("overrun", "robot loop %d ticks behind: skipped", skipped)

    def _controls(self, tick: int) -> None:
        """Apply the control verbs received since the last tick."""
        safety = self.safety
        req = safety.take()
        if req.estop:
            safety.enter_estop(tick, "safe stop until recover")
        if req.recover and safety.active:
            safety.leave()
            self.driven = False  # idle until the holder's next valid command
            self._last_tau[:] = 0.0
            log.info("recovered at tick %d", tick)
        if req.restart:
            if self.on_restart is not None:
                self.on_restart()
            safety.restart_counters(keep_reflex=False)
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
        if mon.miss(state.tick, time.monotonic_ns()):
            log.error(
                "reflex: %d consecutive missed commands at tick %d "
                "(communication_constraints_violation); send recover",
                mon.consecutive_misses,
                state.tick,
            )
        return False
