"""What the bridge sends each cycle: the motion phases and the safe stop (pure, no I/O).

Phases::

    IDLE ──first command──▶ RUN ──stop(reason)──▶ STOPPING ──still or timed out──▶ IDLE / HALTED / DONE
      ▲                      │  (misses: the last torque is held)   (tau = -D dq)
      └──────recover─────── HALTED ◀──────── fault (the robot already ended the motion)

- IDLE: no motion runs; the robot holds itself (its own idle controller).
- RUN: torque control with the controller's commands; a missing command repeats the
  last torque (as the FCI does with a late packet).
- STOPPING: damping ``tau = -D dq`` until every joint is slower than ``stop_speed``, or
  after ``damp_time`` at the latest; then the motion is finished (``motion_finished``).
  Commands are ignored.
- HALTED: safe stop held (reflex / e-stop); nothing runs until ``recover``.
- DONE: stopped for shutdown; the loop exits.

The caller owns the deadline statistics (:class:`robot_runtime.deadline.DeadlineMonitor`)
and decides when to stop; this class only turns a phase and a joint velocity into an
:class:`Action` and the torque to send (before shaping).
"""

from __future__ import annotations

import enum

import numpy as np
from numpy.typing import NDArray

from rabic_contract.errors import ParameterError

FloatArray = NDArray[np.float64]


class Phase(enum.Enum):
    """Motion phase of the bridge."""

    IDLE = "idle"
    RUN = "run"
    STOPPING = "stopping"
    HALTED = "halted"
    DONE = "done"


class Action(enum.Enum):
    """What to do with libfranka this cycle."""

    READ = "read"  # no motion: only read the next state
    START = "start"  # start torque control, then send the torque
    SEND = "send"  # send the torque
    FINISH = "finish"  # send the torque with motion_finished: the motion ends


# After-stop phases allowed, most severe last: a later, more severe stop request wins.
_SEVERITY = {Phase.IDLE: 0, Phase.HALTED: 1, Phase.DONE: 2}


class MotionSupervisor:
    """The bridge's motion state machine.

    Attributes:
        phase: the current :class:`Phase`.
        tau: the torque to send this cycle (before shaping) [Nm], shape (dof,), owned.
        stop_reason: why the current or last stop began (``""``: none yet).
        stops: number of safe stops begun.
    """

    def __init__(
        self, damping_Nms_per_rad: FloatArray, stop_speed_rad_per_s: float, damp_time_s: float
    ) -> None:
        """Set up the safe stop.

        Args:
            damping_Nms_per_rad: D of ``tau = -D dq`` [Nm s/rad], shape (dof,), > 0.
            stop_speed_rad_per_s: the motion is finished once every ``|dq|`` is below, > 0.
            damp_time_s: ... or this long after the stop began [s], > 0.

        Raises:
            ParameterError: invalid settings.
        """
        d = np.asarray(damping_Nms_per_rad, dtype=np.float64).copy()
        if d.ndim != 1 or not np.all(np.isfinite(d)) or np.any(d <= 0):
            raise ParameterError("damping_Nms_per_rad", f"got {d!r}", "finite values > 0, shape (dof,)")
        if not (stop_speed_rad_per_s > 0 and np.isfinite(stop_speed_rad_per_s)):
            raise ParameterError("stop_speed_rad_per_s", f"got {stop_speed_rad_per_s!r}", "> 0")
        if not (damp_time_s > 0 and np.isfinite(damp_time_s)):
            raise ParameterError("damp_time_s", f"got {damp_time_s!r}", "> 0 [s]")
        self._neg_d = -d
        self._stop_speed = float(stop_speed_rad_per_s)
        self._damp_ns = int(damp_time_s * 1e9)
        self.phase = Phase.IDLE
        self.tau = np.zeros(d.shape)
        self._last_cmd = np.zeros(d.shape)
        self._abs = np.zeros(d.shape)
        self._after = Phase.IDLE
        self._stop_t0_ns = 0
        self.stop_reason = ""
        self.stops = 0

    @property
    def dof(self) -> int:
        """Number of joints."""
        return int(self.tau.size)

    @property
    def in_motion(self) -> bool:
        """A torque-control motion is running (RUN or STOPPING)."""
        return self.phase in (Phase.RUN, Phase.STOPPING)

    @property
    def accepts_commands(self) -> bool:
        """Commands count this cycle (IDLE: the first one starts the motion; RUN)."""
        return self.phase in (Phase.IDLE, Phase.RUN)

    @property
    def after_stop(self) -> Phase:
        """Where the current stop ends (meaningful in STOPPING)."""
        return self._after

    def cycle(self, now_ns: int, dq_rad_per_s: FloatArray, command: FloatArray | None) -> Action:
        """Decide this cycle.

        Args:
            now_ns: monotonic time [ns] (for the damping timeout).
            dq_rad_per_s: joint velocities of the state just read [rad/s], shape (dof,).
            command: the in-time command answering that state [Nm], or None (none came, or
                commands are not accepted now).

        Returns:
            The action; the torque is in :attr:`tau` (for START, SEND, FINISH).
        """
        phase = self.phase
        if phase is Phase.RUN:
            if command is not None:
                np.copyto(self._last_cmd, command)
            np.copyto(self.tau, self._last_cmd)  # a miss holds the last torque
            return Action.SEND
        if phase is Phase.IDLE:
            if command is None:
                return Action.READ
            np.copyto(self._last_cmd, command)
            np.copyto(self.tau, command)
            self.phase = Phase.RUN
            return Action.START
        if phase is Phase.STOPPING:
            np.multiply(self._neg_d, dq_rad_per_s, out=self.tau)
            np.abs(dq_rad_per_s, out=self._abs)
            still = bool(self._abs.max() < self._stop_speed)
            if still or now_ns - self._stop_t0_ns >= self._damp_ns:
                self.phase = self._after
                return Action.FINISH
            return Action.SEND
        return Action.READ

    def stop(self, reason: str, then: Phase, now_ns: int) -> None:
        """Begin a safe stop for ``reason``, ending in ``then`` (IDLE, HALTED or DONE).

        Without a motion the phase becomes ``then`` at once (never less severe than it
        is: a HALTED bridge stays halted until :meth:`recover`).
        """
        if then not in _SEVERITY:
            raise ValueError(f"a stop ends in IDLE, HALTED or DONE, not {then}")
        phase = self.phase
        if phase is Phase.RUN:
            self.phase = Phase.STOPPING
            self._after = then
            self._stop_t0_ns = now_ns
            self.stop_reason = reason
            self.stops += 1
        elif phase is Phase.STOPPING:
            if _SEVERITY[then] > _SEVERITY[self._after]:
                self._after = then
                self.stop_reason = reason
        elif phase is Phase.IDLE or (phase is Phase.HALTED and then is Phase.DONE):
            self.phase = then
            if then is not Phase.IDLE:
                self.stop_reason = reason

    def fault(self, reason: str) -> None:
        """The robot ended the motion itself (a libfranka error): hold the safe stop."""
        if self.phase is not Phase.DONE:
            self.phase = Phase.HALTED
        self.stop_reason = reason

    def recover(self) -> bool:
        """Leave HALTED for IDLE; returns whether it did."""
        if self.phase is not Phase.HALTED:
            return False
        self.phase = Phase.IDLE
        self._last_cmd.fill(0.0)
        return True
