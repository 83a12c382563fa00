"""The bridge loop: libfranka's 1 kHz cycle paces it, the Zenoh side is the emulator's.

Per cycle (state ``k`` is read from libfranka at ``t_read``):

1. publish state ``k`` (seq ``k``) on ``rabic/{robot}/state``;
2. wait for the command answering it - never past ``t_read + deadline`` (the wait is an
   event with that timeout, so the cycle is never blocked longer). In time: it is the
   torque. Late or missing: the last torque is held and a miss counted (the emulator's
   statistics, :class:`~robot_runtime.deadline.DeadlineMonitor`); ``miss_limit``
   consecutive misses begin the safe stop (damping, then ``motion_finished``) and the
   reflex ``communication_constraints_violation``, held until ``recover``;
3. shape the torque (finite, 87 / 12 Nm, 1000 Nm/s; :class:`~franka_bridge.shaping.TorqueShaper`)
   and write it - gravity is the robot's business, never added here;
4. health at 10 Hz, the lease;
5. sleep until just before state ``k+1`` is due, then block in libfranka's read.
   pylibfranka holds the interpreter lock while it blocks, so the Zenoh callbacks
   (commands, control queries) run in the sleeps and waits of steps 2 and 5.

The motion phases and the safe stop are :class:`~franka_bridge.supervisor.MotionSupervisor`'s.
libfranka errors end the motion (the robot already stopped): the bridge logs them with
the last states, reports them in ``health`` (reflex, reason), and recovers only on an
explicit ``recover`` (``automatic_error_recovery``; after a lost connection, a reconnect).
"""

from __future__ import annotations

import logging
import sys
import time
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from franka_bridge.config import BridgeConfig
from franka_bridge.franka_backend import RobotConnectionLost, RobotFault
from franka_bridge.record import OUTCOME_HIT, OUTCOME_MISS, OUTCOME_NONE, CycleRecord
from franka_bridge.shaping import TorqueShaper
from franka_bridge.supervisor import Action, MotionSupervisor, Phase
from rabic_contract.errors import RabicError
from rabic_contract.messages import REFLEX_COMMUNICATION, REFLEX_ESTOP, HealthMsg
from rabic_contract.robot import MODE_ESTOP, MODE_IDLE, MODE_MOVE, MODE_REFLEX, RobotMeta, RobotState
from rabic_contract.rt import RealtimeConfig, RealtimeScope
from robot_runtime.endpoint import RobotEndpoint
from robot_runtime.safety import SafeStop

log = logging.getLogger("rabic.bridge")

FloatArray = NDArray[np.float64]

REFLEX_CONNECTION_LOST = "connection_lost"
HISTORY = 5
"""States kept for the error log."""
OFFLINE_PERIOD_S = 0.1
"""Without a robot connection the bridge only publishes health, at this period."""


class TorqueRobot(Protocol):
    """What the loop needs from the robot (:class:`~franka_bridge.franka_backend.FrankaRobot`)."""

    meta: RobotMeta
    state: RobotState
    raw: Any
    robot_mode: str
    robot_time_s: float
    robot_dt_s: float

    @property
    def in_motion(self) -> bool: ...

    def read(self) -> RobotState: ...

    def start(self) -> None: ...

    def write(self, tau_Nm: np.ndarray, *, finish: bool = False) -> None: ...

    def abort(self) -> None: ...

    def recover(self) -> None: ...

    def connect(self) -> None: ...

    def errors(self) -> str: ...


class CommandSource(Protocol):
    """Where the torque of each cycle comes from (Zenoh, or an in-process controller)."""

    def driver(self) -> str:
        """Who drives the robot now (``""``: nobody, commands are not awaited)."""
        ...

    def wait(self, seq: int, state: RobotState, deadline_ns: int) -> tuple[FloatArray, int] | None:
        """The command answering state ``seq`` and its arrival time [ns], or None at the
        deadline (monotonic [ns])."""
        ...

    def after_write(self) -> None:
        """Work of the cycle that must not delay its torque (e.g. telemetry): called once the
        torque is written (or the cycle had none)."""
        ...

    def close(self) -> None:
        """Let go of what it holds (called once, after the loop has ended)."""
        ...


class ZenohCommands:
    """Commands from the lease holder over Zenoh (the endpoint's command slot)."""

    def __init__(self, endpoint: RobotEndpoint) -> None:
        self.endpoint = endpoint

    def driver(self) -> str:
        """The lease holder."""
        return self.endpoint.lease.holder

    def wait(self, seq: int, state: RobotState, deadline_ns: int) -> tuple[FloatArray, int] | None:
        """Wait on the endpoint's slot until the deadline."""
        del state
        return self.endpoint.wait_command(seq, deadline_ns)

    def after_write(self) -> None:
        """Nothing to do."""

    def close(self) -> None:
        """Nothing held: the endpoint closes itself."""


class FrankaBridge:
    """Runs an FR3 through libfranka behind a :class:`RobotEndpoint`.

    Attributes:
        seq: seq of the next state published.
        cycles: cycles run (states published).
        robot_cycles_lost: robot cycles that passed without the bridge reading them
            (robot time advanced by more than one period between two reads).
        faults: libfranka errors seen.
        last_health: the last health message published.
    """

    def __init__(
        self,
        robot: TorqueRobot,
        endpoint: RobotEndpoint,
        cfg: BridgeConfig,
        *,
        commands: CommandSource | None = None,
        record: CycleRecord | None = None,
    ) -> None:
        self.robot = robot
        self.endpoint = endpoint
        self.cfg = cfg
        self.commands: CommandSource = commands if commands is not None else ZenohCommands(endpoint)
        self.record = record
        endpoint.monitor.miss_limit = cfg.miss_limit
        meta = robot.meta
        n = meta.dof
        self._period_ns = meta.period_ns
        self._period_s = meta.period_s
        self.shaper = TorqueShaper(
            np.asarray(meta.tau_max_Nm, dtype=np.float64),
            np.asarray(meta.tau_rate_max_Nm_per_s, dtype=np.float64),
            meta.period_s,
        )
        self.sup = MotionSupervisor(
            np.asarray(cfg.damping_Nms_per_rad, dtype=np.float64), cfg.stop_speed_rad_per_s, cfg.damp_time_s
        )
        self.seq = 0
        self.cycles = 0
        self.robot_cycles_lost = 0
        self.faults = 0
        self.safety = SafeStop(endpoint)
        self.offline = False
        self.fault_reason = ""
        self.stopped = False
        self.last_health: HealthMsg | None = None
        self._have_state = False
        self._t_read = 0
        self._t0_robot_s: float | None = None
        self._recover_pending = False
        self._hist = np.zeros((HISTORY, 4, n))
        self._hist_t = np.zeros(HISTORY)
        self._hist_phase: list[str] = [""] * HISTORY
        self._hist_next = 0
        self._hist_count = 0

    # --- modes ------------------------------------------------------------------------
    @property
    def estop(self) -> bool:
        """An e-stop is active (until recover)."""
        return self.safety.estop

    @property
    def mode(self) -> str:
        """The protocol mode now."""
        if self.estop or self.robot.robot_mode == "user_stopped":
            return MODE_ESTOP
        if self.endpoint.monitor.reflex or self.robot.robot_mode == "reflex":
            return MODE_REFLEX
        return MODE_MOVE if self.commands.driver() else MODE_IDLE

    @property
    def done(self) -> bool:
        """The loop has ended (stopped for shutdown)."""
        return self.sup.phase is Phase.DONE

    def stop(self) -> None:
        """Ask for a clean stop (from a signal handler or another thread): a running
        motion is damped and finished, then :meth:`run` returns."""
        self.stopped = True

    # --- the loop ---------------------------------------------------------------------
    def run(self) -> int:
        """Run until stopped; returns the number of cycles."""
        cfg = self.cfg
        # priority 80: above the emulator/controller default (50), as libfranka's own examples
        rt = RealtimeConfig(enabled=cfg.rt, cpus=cfg.rt_cpus, priority=80)
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(1e-4)  # Zenoh's callbacks must not wait 5 ms for the GIL
        try:
            with RealtimeScope(rt, "bridge", log):
                while not self.done:
                    if self.offline:
                        self._offline_cycle()
                    else:
                        self._cycle()
        finally:
            sys.setswitchinterval(old_switch)
        return self.cycles

    def _cycle(self) -> None:
        if not self._have_state and not self._read():
            return
        robot, ep, sup = self.robot, self.endpoint, self.sup
        mon = ep.monitor
        st = robot.state
        seq = self.seq
        t_read = self._t_read
        self._controls(st)
        if self.done:
            return
        in_motion = robot.in_motion
        self._fill(st)
        t_send = ep.publish_state(st, seq)
        command: FloatArray | None = None
        t_cmd = 0
        outcome = OUTCOME_NONE
        if sup.accepts_commands and st.mode == MODE_MOVE:
            deadline = t_read + self.cfg.deadline_ns
            got = self.commands.wait(seq, st, deadline)
            if got is not None and got[1] > deadline:
                got = None  # it came while this thread was waking up: too late all the same
            if got is not None:
                command, t_cmd = got
                if sup.phase is Phase.RUN:
                    mon.hit(t_cmd - t_send)
                    outcome = OUTCOME_HIT
            elif sup.phase is Phase.RUN:
                outcome = OUTCOME_MISS
                if mon.miss(st.tick):
                    log.error(
                        "reflex: %d consecutive missed commands at tick %d "
                        "(communication_constraints_violation): holding ended, damping, then "
                        "the motion is finished; send recover",
                        mon.consecutive_misses,
                        st.tick,
                    )
                    sup.stop(REFLEX_COMMUNICATION, Phase.HALTED, time.monotonic_ns())
        else:
            ep.close_window(seq, quiet=True)  # no motion wanted, or the safe stop: not counted
        action = sup.cycle(time.monotonic_ns(), st.dq_rad_per_s, command)
        sent = self._act(action)
        t_write = time.monotonic_ns() if sent is not None else 0
        self.commands.after_write()
        if self.record is not None:
            self.record.add(
                robot.raw,
                seq=seq,
                t_read_ns=t_read,
                t_send_ns=t_send,
                t_cmd_ns=t_cmd,
                t_write_ns=t_write,
                robot_time_s=robot.robot_time_s,
                in_motion=in_motion,
                phase=sup.phase,
                action=action,
                outcome=outcome,
                cmd=command,
                sent=sent,
            )
        self._remember(st)
        self.seq = seq + 1
        self.cycles += 1
        if seq % self.cfg.health_every == 0:
            self._health(st)
        if self.done:
            return
        wake = t_read + self._period_ns - self.cfg.read_lead_ns
        remaining = wake - time.monotonic_ns()
        if remaining > 20_000:
            time.sleep(remaining * 1e-9)
        self._have_state = self._read()

    def _read(self) -> bool:
        """Read the next state; False on a libfranka error (handled)."""
        try:
            self.robot.read()
        except RobotFault as exc:
            self._on_fault(exc)
            return False
        except RobotConnectionLost as exc:
            self._on_lost(exc)
            return False
        now = time.monotonic_ns()
        prev, self._t_read = self._t_read, now
        dt_robot_ns = round(self.robot.robot_dt_s * 1e9)
        if prev:
            self.endpoint.monitor.add_jitter(max(0, (now - prev) - dt_robot_ns))
        if dt_robot_ns > self._period_ns * 3 // 2 and prev:
            self.robot_cycles_lost += round(dt_robot_ns / self._period_ns) - 1
        return True

    def _fill(self, st: RobotState) -> None:
        robot = self.robot
        t = robot.robot_time_s
        if self._t0_robot_s is None or t < self._t0_robot_s:
            self._t0_robot_s = t  # first state, or the robot's clock restarted
        st.time_s = t - self._t0_robot_s
        st.tick = round(st.time_s / self._period_s)
        if not robot.in_motion:
            st.tau_cmd_Nm.fill(0.0)  # no user torque: the robot holds itself
        st.torque_limited = robot.in_motion and self.shaper.limited
        st.mode = self.mode
        st.reflex = st.mode in (MODE_REFLEX, MODE_ESTOP)

    def _act(self, action: Action) -> FloatArray | None:
        """Carry out ``action``; returns the torque written (None: nothing written)."""
        if action is Action.READ:
            return None
        robot, sup = self.robot, self.sup
        try:
            if action is Action.START:
                self.shaper.reset()
                robot.start()
                log.info("torque control started for %r", self.commands.driver())
            out = self.shaper.shape(sup.tau)
            robot.write(out, finish=action is Action.FINISH)
        except RobotFault as exc:
            self._on_fault(exc)
            return None
        except RobotConnectionLost as exc:
            self._on_lost(exc)
            return None
        if action is Action.FINISH:
            log.info(
                "safe stop (%s) done: motion finished, robot %s",
                sup.stop_reason,
                {Phase.IDLE: "idle", Phase.HALTED: "halted until recover", Phase.DONE: "released"}.get(
                    sup.phase, sup.phase.value
                ),
            )
        return out

    # --- control verbs, lease ---------------------------------------------------------
    def _controls(self, st: RobotState) -> None:
        sup, safety = self.sup, self.safety
        req = safety.take()
        now = time.monotonic_ns()
        if req.estop and safety.enter_estop(st.tick, "damping, then the motion is finished; send recover"):
            sup.stop(REFLEX_ESTOP, Phase.HALTED, now)
        if req.recover:
            self._recover_pending = True
        if self._recover_pending and sup.phase is not Phase.STOPPING:
            self._recover_pending = False
            self._recover(st)
        if req.restart:
            self._t0_robot_s = self.robot.robot_time_s
            safety.restart_counters(keep_reflex=True)  # a real robot leaves a safe stop only on recover
            log.info("scenario restarted: tick and time from 0, counters reset")
        if self.stopped:
            sup.stop("shutdown", Phase.DONE, now)
        if sup.phase is Phase.RUN and not self.commands.driver():
            log.info("lease released or lapsed: damping, then the motion is finished")
            sup.stop("released", Phase.IDLE, now)

    def _recover(self, st: RobotState) -> None:
        mon, sup, robot = self.endpoint.monitor, self.sup, self.robot
        if not (sup.phase is Phase.HALTED or self.estop or mon.reflex or robot.robot_mode == "reflex"):
            log.info("recover: nothing to recover")
            return
        if self.fault_reason or robot.robot_mode == "reflex":
            try:
                robot.recover()
            except RobotFault as exc:
                log.error("automatic error recovery failed (%s): still halted", exc)
                return
            except RobotConnectionLost as exc:
                self._on_lost(exc)
                return
            log.info("automatic error recovery done (%s)", self.fault_reason or "robot reflex")
        self.fault_reason = ""
        self.safety.leave()
        sup.recover()
        self.shaper.reset()
        log.info("recovered at tick %d: the next command starts a motion", st.tick)

    def _health(self, st: RobotState) -> None:
        self.last_health = self.safety.publish_health(st.tick, self.mode)

    # --- errors -----------------------------------------------------------------------
    def _on_fault(self, exc: RobotFault) -> None:
        self.faults += 1
        self.robot.abort()
        self.fault_reason = exc.reason
        self.sup.fault(exc.reason)
        mon = self.endpoint.monitor
        if not mon.reflex:
            mon.trip(exc.reason, self.robot.state.tick)
        log.error(
            "robot fault (%s). The motion is over; safe stop held until recover. "
            "Robot errors: %s. Last states:\n%s",
            exc,
            self.robot.errors() or "none reported",
            self.history_text(),
        )
        if self.stopped:
            self.sup.stop("shutdown", Phase.DONE, time.monotonic_ns())

    def _on_lost(self, exc: RobotConnectionLost) -> None:
        self.faults += 1
        self.offline = True
        self._have_state = False
        self.robot.abort()
        self.fault_reason = REFLEX_CONNECTION_LOST
        self.sup.fault(REFLEX_CONNECTION_LOST)
        mon = self.endpoint.monitor
        if not mon.reflex or mon.reflex_reason != REFLEX_CONNECTION_LOST:
            mon.trip(REFLEX_CONNECTION_LOST, self.robot.state.tick)
        log.error(
            "lost the robot (%s): no state, no motion; health keeps reporting. "
            "Send recover to reconnect. Last states:\n%s",
            exc,
            self.history_text(),
        )

    def _offline_cycle(self) -> None:
        time.sleep(OFFLINE_PERIOD_S)
        recover = self.safety.take().recover
        if self.stopped:
            self.sup.stop("shutdown", Phase.DONE, time.monotonic_ns())
            return
        self.last_health = self.safety.publish_health(self.robot.state.tick, MODE_REFLEX)
        if not recover:
            return
        try:
            self.robot.connect()
        except RabicError as exc:
            log.error("reconnect failed: %s", exc)
            return
        self.offline = False
        self.fault_reason = ""
        self.safety.leave()
        self.sup.recover()
        self.shaper.reset()
        self._t_read = 0
        log.info("reconnected to the robot: the next command starts a motion")

    def _remember(self, st: RobotState) -> None:
        k = self._hist_next
        h = self._hist[k]
        h[0] = st.q_rad
        h[1] = st.dq_rad_per_s
        h[2] = st.tau_cmd_Nm
        h[3] = st.tau_measured_Nm
        self._hist_t[k] = st.time_s
        self._hist_phase[k] = self.sup.phase.value
        self._hist_next = (k + 1) % HISTORY
        self._hist_count = min(self._hist_count + 1, HISTORY)

    def history_text(self) -> str:
        """The last states (oldest first), one line each, for the error log."""
        if not self._hist_count:
            return "  (none)"
        lines = []
        for i in range(self._hist_count):
            k = (self._hist_next - self._hist_count + i) % HISTORY
            h = self._hist[k]
            fields = " ".join(
                f"{name}=[{' '.join(f'{v:+.3f}' for v in row)}]"
                for name, row in zip(("q", "dq", "tau_J_d", "tau_J"), h, strict=True)
            )
            lines.append(f"  t={self._hist_t[k]:.3f} s {self._hist_phase[k]:8s} {fields}")
        return "\n".join(lines)
