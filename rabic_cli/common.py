"""Shared CLI pieces: logging set-up, the loop processes' real-time options, and waiting for a
recorder before the loop starts."""

from __future__ import annotations

import logging
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # every `rabic` command imports this module: no zenoh at start-up
    import zenoh

    from rabic_contract.proc import Child

log = logging.getLogger("rabic.up")

RECORDER_READY_TIMEOUT_S = 30.0
"""How long `rabic up --record` (and the soak) wait for the recorder's subscriptions before
they start the controller [s] (its imports take seconds on a loaded machine)."""


def setup_logging(verbose: bool = False) -> None:
    """Log lines to stderr with the process role."""
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )


def loop_rt_argv(rt: bool, idle_poll: bool = True) -> tuple[list[str], list[str]]:
    """The real-time options of the emulator and of the controller that `rabic up` and the
    loop benchmarks start: each on its own CPU (the emulator on 1, the controller on 0) with
    real time, or ``--no-rt`` for both; ``idle_poll=False`` adds ``--no-idle-poll``."""
    if not rt:
        return ["--no-rt"], ["--no-rt"]
    poll = [] if idle_poll else ["--no-idle-poll"]
    return ["--rt", "--cpus", "1", *poll], ["--rt", "--cpus", "0", *poll]


def wait_recorder(session: zenoh.Session, robot: str, recorder: Child) -> bool:
    """Until the recorder subscribes to the robot's states, at most
    :data:`RECORDER_READY_TIMEOUT_S`; returns whether it did. The caller starts the
    controller after it, so the recording holds the controller's whole run: on a loaded
    machine the recorder's start-up took ~0.5 s longer than the robot's and the first
    commands went unrecorded, and a recorder that joined the running loop lost 5 commands in
    its first 5 ms (soak k, 2026-12-24) while its links to the processes were being set up."""
    from rabic_contract.keys import RobotKeys
    from rabic_contract.zenoh_config import wait_matched

    pub = session.declare_publisher(RobotKeys.for_robot(robot).state)  # never put: only matched
    try:
        subscribed = wait_matched(pub, RECORDER_READY_TIMEOUT_S, give_up=lambda: not recorder.alive())
        if not subscribed and recorder.alive():  # (if it exited, the caller's loop stops everything)
            log.warning(
                "the recorder did not subscribe within %.0f s: starting the controller anyway "
                "(the recording may miss its start)",
                RECORDER_READY_TIMEOUT_S,
            )
        return subscribed
    finally:
        pub.undeclare()
