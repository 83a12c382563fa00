"""RunLog: block recording of attached buffers gives exactly the per-field log."""

from __future__ import annotations

import numpy as np
import pytest

from controller_service.base import make_controller
from controller_service.params import load_shipped
from controller_service.trajectories import paper_fr3_trajectory
from rabic_contract.robot import RobotState
from rabic_scenarios.runlog import BufferLog, RunLog

FIELDS = (
    *("t_s", "q", "dq", "tau_cmd", "tau_applied", "tau_measured", "tau_ext", "theta_d", "theta_r"),
    *("xi1", "xi2", "z", "psi_hat", "phi_hat", "contact_force", "torque_limited"),
)


def _state(rows: np.ndarray | None) -> RobotState:
    if rows is None:
        return RobotState(dof=7)
    return RobotState(
        dof=7,
        q_rad=rows[0],
        dq_rad_per_s=rows[1],
        tau_cmd_Nm=rows[2],
        tau_measured_Nm=rows[3],
        tau_ext_Nm=rows[4],
    )


def test_buffer_log_copies_blocks_and_keeps_other_buffers_apart() -> None:
    block = np.zeros((4, 3))
    own = np.zeros(3)
    log = BufferLog(5, {"a": block[1], "b": block[2:4].T, "c": own})
    assert len(log.pairs) == 2  # one row range of the block, one standalone buffer
    for k in range(5):
        block[:] = np.arange(12.0).reshape(4, 3) + k
        own[:] = -k
        log.record(k)
    np.testing.assert_array_equal(log.views["a"][4], block[1])
    np.testing.assert_array_equal(log.views["b"][4], block[2:4].T)
    np.testing.assert_array_equal(log.views["c"][:, 0], -np.arange(5.0))


@pytest.mark.parametrize("params_name", ["paper_fr3_rabic", "paper_fr3_pd"])
@pytest.mark.parametrize("state_rows", [True, False])
def test_attached_log_equals_the_field_by_field_log(params_name: str, state_rows: bool) -> None:
    steps, traj = 50, paper_fr3_trajectory()
    params = load_shipped(params_name)
    n_terms = getattr(params, "n_terms", 1)
    ctrl = make_controller(params, traj, 1e-3)
    state = _state(np.zeros((5, 7)) if state_rows else None)
    fast, slow = RunLog(steps, 7, n_terms), RunLog(steps, 7, n_terms)
    fast.attach(state, ctrl)
    rng = np.random.default_rng(0)
    ev = traj.evaluator()
    ev.evaluate(0.0)
    state.q_rad[:] = ev.q
    ctrl.reset(0.0, state.q_rad, state.dq_rad_per_s)
    for k in range(steps):
        state.time_s = k * 1e-3
        state.q_rad += rng.normal(0.0, 1e-3, 7)
        state.dq_rad_per_s[:] = rng.normal(0.0, 1e-2, 7)
        state.tau_ext_Nm[:] = rng.normal(0.0, 0.1, 7)
        state.contact_force_N = float(k)
        state.torque_limited = k % 3 == 0
        fast.record_state(k, state)
        slow.record_state(k, state)
        tau = ctrl.compute(state.time_s, state.q_rad, state.dq_rad_per_s, state.tau_ext_Nm)
        fast.record_controller(k, ctrl)
        slow.record_controller(k, ctrl)
        state.tau_cmd_Nm[:] = tau
    fast.check_attached()
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
    fast.trim(20)
    assert fast.q.shape == (20, 7) and fast.phi_hat.shape == (20, 7, n_terms)


def test_check_attached_notices_a_replaced_buffer() -> None:
    ctrl = make_controller(load_shipped("paper_fr3_pd"), paper_fr3_trajectory(), 1e-3)
    log = RunLog(3, 7, 1)
    log.attach(_state(None), ctrl)
    log.check_attached()
    ctrl.tau = np.zeros(7)
    with pytest.raises(RuntimeError, match="replaced"):
        log.check_attached()
