"""The bridge's motion phases: hold on a miss, damp, finish; halted until recover."""

from __future__ import annotations

import numpy as np
import pytest

from franka_bridge.supervisor import Action, MotionSupervisor, Phase
from rabic_contract.errors import ParameterError
from rabic_contract.messages import REFLEX_COMMUNICATION
from robot_runtime.deadline import DeadlineMonitor

D = np.array([10.0, 10.0, 10.0, 10.0, 4.0, 4.0, 2.0])
MS = 1_000_000


def _sup(damp_time_s: float = 1.0) -> MotionSupervisor:
    return MotionSupervisor(D, 0.02, damp_time_s)


def test_idle_reads_until_the_first_command_starts_the_motion() -> None:
    sup = _sup()
    still = np.zeros(7)
    assert sup.cycle(0, still, None) is Action.READ
    assert sup.phase is Phase.IDLE and not sup.in_motion
    cmd = np.full(7, 0.3)
    assert sup.cycle(MS, still, cmd) is Action.START
    assert sup.phase is Phase.RUN and sup.in_motion
    np.testing.assert_array_equal(sup.tau, cmd)


def test_a_miss_holds_the_last_command() -> None:
    sup = _sup()
    still = np.zeros(7)
    sup.cycle(0, still, np.full(7, 0.3))
    cmd = np.arange(7.0)
    assert sup.cycle(MS, still, cmd) is Action.SEND
    cmd[:] = -99.0  # the caller's buffer may change afterwards (Zenoh slot)
    assert sup.cycle(2 * MS, still, None) is Action.SEND
    np.testing.assert_array_equal(sup.tau, np.arange(7.0))


def test_the_safe_stop_damps_then_finishes_when_still() -> None:
    sup = _sup()
    sup.cycle(0, np.zeros(7), np.ones(7))
    sup.stop(REFLEX_COMMUNICATION, Phase.HALTED, MS)
    assert sup.phase is Phase.STOPPING and not sup.accepts_commands
    dq = np.array([0.5, -0.2, 0.1, 0.0, 0.3, -0.3, 1.0])
    assert sup.cycle(2 * MS, dq, np.full(7, 5.0)) is Action.SEND  # commands are ignored
    np.testing.assert_allclose(sup.tau, -D * dq)
    assert sup.cycle(3 * MS, np.full(7, 0.019), None) is Action.FINISH
    np.testing.assert_allclose(sup.tau, -D * 0.019)
    assert sup.phase is Phase.HALTED and sup.stop_reason == REFLEX_COMMUNICATION
    assert sup.cycle(4 * MS, np.zeros(7), np.ones(7)) is Action.READ


def test_the_safe_stop_finishes_at_the_latest_after_the_damp_time() -> None:
    sup = _sup(damp_time_s=0.05)
    sup.cycle(0, np.zeros(7), np.ones(7))
    sup.stop("released", Phase.IDLE, 0)
    moving = np.full(7, 1.0)
    assert sup.cycle(49 * MS, moving, None) is Action.SEND
    assert sup.cycle(50 * MS, moving, None) is Action.FINISH
    assert sup.phase is Phase.IDLE


def test_a_more_severe_stop_wins_and_halted_stays_halted() -> None:
    sup = _sup()
    sup.cycle(0, np.zeros(7), np.ones(7))
    sup.stop("released", Phase.IDLE, 0)
    sup.stop("estop", Phase.HALTED, 0)
    sup.stop("released", Phase.IDLE, 0)
    assert sup.after_stop is Phase.HALTED and sup.stop_reason == "estop"
    sup.cycle(MS, np.zeros(7), None)
    assert sup.phase is Phase.HALTED
    sup.stop("released", Phase.IDLE, 0)
    assert sup.phase is Phase.HALTED
    sup.stop("shutdown", Phase.DONE, 0)
    assert sup.phase is Phase.DONE


def test_stop_without_motion_goes_straight_to_its_end() -> None:
    sup = _sup()
    sup.stop("estop", Phase.HALTED, 0)
    assert sup.phase is Phase.HALTED
    assert sup.recover()
    assert sup.phase is Phase.IDLE
    assert not sup.recover()
    sup.stop("shutdown", Phase.DONE, 0)
    assert sup.phase is Phase.DONE


def test_a_fault_halts_and_recover_starts_over_from_idle() -> None:
    sup = _sup()
    sup.cycle(0, np.zeros(7), np.ones(7))
    sup.fault("joint_velocity_violation")
    assert sup.phase is Phase.HALTED and not sup.in_motion
    assert sup.stop_reason == "joint_velocity_violation"
    assert sup.recover()
    assert sup.cycle(MS, np.zeros(7), None) is Action.READ
    assert sup.cycle(2 * MS, np.zeros(7), np.full(7, 0.1)) is Action.START


def test_with_the_deadline_monitor_misses_hold_then_the_limit_damps() -> None:
    """The bridge's composition: hold for miss_limit - 1 misses, damp from the limit on."""
    limit = 5
    sup, mon = _sup(), DeadlineMonitor(miss_limit=limit)
    dq = np.full(7, 0.1)
    sup.cycle(0, dq, np.full(7, 0.7))
    actions, taus = [], []
    for k in range(1, 10):
        tripped = mon.miss(k)
        if tripped:
            sup.stop(REFLEX_COMMUNICATION, Phase.HALTED, k * MS)
        actions.append(sup.cycle(k * MS, dq, None))
        taus.append(sup.tau.copy())
    assert actions[: limit - 1] == [Action.SEND] * (limit - 1)
    for tau in taus[: limit - 1]:
        np.testing.assert_array_equal(tau, np.full(7, 0.7))
    np.testing.assert_allclose(taus[limit - 1], -D * dq)
    assert mon.reflex and mon.reflex_reason == REFLEX_COMMUNICATION
    assert sup.phase is Phase.STOPPING


@pytest.mark.parametrize(
    ("damping", "speed", "time_s"),
    [(np.zeros(7), 0.02, 1.0), (D, 0.0, 1.0), (D, 0.02, 0.0), (np.full(7, np.nan), 0.02, 1.0)],
)
def test_invalid_settings_are_refused(damping: np.ndarray, speed: float, time_s: float) -> None:
    with pytest.raises(ParameterError):
        MotionSupervisor(damping, speed, time_s)


def test_stop_must_end_in_a_resting_phase() -> None:
    with pytest.raises(ValueError, match="IDLE, HALTED or DONE"):
        _sup().stop("x", Phase.RUN, 0)
