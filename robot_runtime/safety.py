"""The safe stop and the periodic health, as both robot loops (the emulator's
:class:`~robot_runtime.loop.RobotLoop` and the FR3 bridge) handle them.

A robot is in its safe stop while an e-stop or a reflex (the deadline monitor's, or the
robot's own) is active; it leaves it only on an explicit ``recover``. The control verbs
arrive on Zenoh's threads as flags (:class:`~robot_runtime.endpoint.ControlFlags`); the
loop takes them once per tick with :meth:`SafeStop.take`, so a verb never changes the
robot in the middle of a tick.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

from rabic_contract.messages import REFLEX_ESTOP, HealthMsg
from rabic_contract.robot import MODE_ESTOP, MODE_IDLE, MODE_MOVE, MODE_REFLEX
from robot_runtime.endpoint import RobotEndpoint

log = logging.getLogger("rabic.robot")


@dataclass(frozen=True, slots=True)
class ControlRequests:
    """The control verbs received since the last tick."""

    estop: bool = False
    recover: bool = False
    restart: bool = False


class SafeStop:
    """E-stop and reflex state of one robot, and its health publication.

    Attributes:
        estop: an e-stop is active (until recover).
    """

    def __init__(self, endpoint: RobotEndpoint) -> None:
        self.endpoint = endpoint
        self.monitor = endpoint.monitor
        self.estop = False

    def take(self) -> ControlRequests:
        """The verbs received since the last call (cleared)."""
        estop, recover, restart = self.endpoint.flags.take()
        return ControlRequests(estop, recover, restart)

    @property
    def active(self) -> bool:
        """An e-stop or a reflex holds the robot."""
        return self.estop or self.monitor.reflex

    def mode(self, driven: bool) -> str:
        """The protocol mode: e-stop, reflex, moving (``driven``: a controller commands it)
        or idle."""
        if self.estop:
            return MODE_ESTOP
        if self.monitor.reflex:
            return MODE_REFLEX
        return MODE_MOVE if driven else MODE_IDLE

    def enter_estop(self, tick: int, then: str) -> bool:
        """Begin an e-stop at ``tick`` (``then``: what the robot does, for the log); False if
        one is already active."""
        if self.estop:
            return False
        self.estop = True
        self.monitor.trip(REFLEX_ESTOP, tick)
        log.warning("e-stop at tick %d: %s", tick, then)
        return True

    def leave(self) -> None:
        """End the e-stop and the reflex (an explicit recover); the miss run starts over."""
        self.estop = False
        self.monitor.recover()

    def restart_counters(self, *, keep_reflex: bool) -> None:
        """A scenario restart: the deadline statistics start over. ``keep_reflex``: a reflex
        stays active (a real robot leaves a safe stop only on recover); else the restart
        also ends the e-stop and the reflex (an emulator restarts from scratch)."""
        mon = self.monitor
        reason, tick = mon.reflex_reason, mon.reflex_tick
        mon.reset()
        if keep_reflex and reason:
            mon.trip(reason, tick)
        else:
            self.estop = False

    def publish_health(self, tick: int, mode: str) -> HealthMsg:
        """Expire a lapsed lease (logged), then publish and return the health message."""
        ep = self.endpoint
        lost = ep.lease.expire(time.monotonic_ns())
        if lost:
            log.warning("lease of %r lapsed: no command for %.1f s", lost, ep.lease.timeout_ns * 1e-9)
        msg = ep.health(tick, mode)
        ep.publish_health(msg)
        return msg
