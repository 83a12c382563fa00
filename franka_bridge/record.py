"""Per-cycle record of the bridge: what libfranka read and what the bridge sent.

Preallocated rows (no allocation in the loop), saved to an ``.npz`` at the end. The raw
fields are copied from pylibfranka's own ``RobotState`` object, independently of the
conversion into the published ``state``, so a record checks that conversion.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from franka_bridge.supervisor import Action, Phase

PHASE_CODES = {p: i for i, p in enumerate(Phase)}
ACTION_CODES = {a: i for i, a in enumerate(Action)}
OUTCOME_NONE, OUTCOME_HIT, OUTCOME_MISS = -1, 1, 0
"""Per cycle: no command expected (idle, stopping, halted), in time, missed."""


class CycleRecord:
    """Rows ``0..count-1`` of every recorded cycle (the first ``capacity`` cycles).

    Row fields:
        seq: state seq published.
        t_read_ns, t_send_ns: libfranka's read returned; the state was published.
        t_cmd_ns: the command arrived (0: none).
        t_write_ns: the write returned (0: nothing written).
        robot_time_s: the robot's clock.
        in_motion: a torque motion ran when the state was read (its ``tau_cmd_Nm`` is
            libfranka's ``tau_J_d``, else 0).
        phase, action: codes of :data:`PHASE_CODES` and :data:`ACTION_CODES` (after the cycle).
        outcome: :data:`OUTCOME_HIT`, :data:`OUTCOME_MISS` or :data:`OUTCOME_NONE`.
        cmd: the command's torque before shaping (0: none) [Nm].
        sent: the torque written [Nm].
        q, dq, tau_J, tau_J_d, tau_ext_hat_filtered, O_T_EE, O_F_ext_hat_K,
        control_command_success_rate, robot_mode (int): libfranka's raw state.
    """

    def __init__(self, capacity: int, dof: int = 7) -> None:
        self.capacity = capacity
        self.count = 0
        n = dof
        z = np.zeros
        self.rows: dict[str, np.ndarray] = {
            "seq": z(capacity, dtype=np.int64),
            "t_read_ns": z(capacity, dtype=np.int64),
            "t_send_ns": z(capacity, dtype=np.int64),
            "t_cmd_ns": z(capacity, dtype=np.int64),
            "t_write_ns": z(capacity, dtype=np.int64),
            "robot_time_s": z(capacity),
            "in_motion": z(capacity, dtype=bool),
            "phase": z(capacity, dtype=np.int8),
            "action": z(capacity, dtype=np.int8),
            "outcome": z(capacity, dtype=np.int8),
            "cmd": z((capacity, n)),
            "sent": z((capacity, n)),
            "q": z((capacity, n)),
            "dq": z((capacity, n)),
            "tau_J": z((capacity, n)),
            "tau_J_d": z((capacity, n)),
            "tau_ext_hat_filtered": z((capacity, n)),
            "O_T_EE": z((capacity, 16)),
            "O_F_ext_hat_K": z((capacity, 6)),
            "control_command_success_rate": z(capacity),
            "robot_mode": z(capacity, dtype=np.int8),
        }

    def add(
        self,
        raw: Any,
        *,
        seq: int,
        t_read_ns: int,
        t_send_ns: int,
        t_cmd_ns: int,
        t_write_ns: int,
        robot_time_s: float,
        in_motion: bool,
        phase: Phase,
        action: Action,
        outcome: int,
        cmd: np.ndarray | None,
        sent: np.ndarray | None,
    ) -> None:
        """Record one cycle (ignored once full)."""
        k = self.count
        if k >= self.capacity:
            return
        r = self.rows
        r["seq"][k] = seq
        r["t_read_ns"][k] = t_read_ns
        r["t_send_ns"][k] = t_send_ns
        r["t_cmd_ns"][k] = t_cmd_ns
        r["t_write_ns"][k] = t_write_ns
        r["robot_time_s"][k] = robot_time_s
        r["in_motion"][k] = in_motion
        r["phase"][k] = PHASE_CODES[phase]
        r["action"][k] = ACTION_CODES[action]
        r["outcome"][k] = outcome
        if cmd is not None:
            r["cmd"][k] = cmd
        if sent is not None:
            r["sent"][k] = sent
        if raw is not None:
            r["q"][k] = raw.q
            r["dq"][k] = raw.dq
            r["tau_J"][k] = raw.tau_J
            r["tau_J_d"][k] = raw.tau_J_d
            r["tau_ext_hat_filtered"][k] = raw.tau_ext_hat_filtered
            r["O_T_EE"][k] = raw.O_T_EE
            r["O_F_ext_hat_K"][k] = raw.O_F_ext_hat_K
            r["control_command_success_rate"][k] = raw.control_command_success_rate
            r["robot_mode"][k] = int(raw.robot_mode)
        self.count = k + 1

    def save(self, path: str) -> None:
        """Write the recorded rows to an .npz file."""
        k = self.count
        arrays: dict[str, Any] = {name: a[:k] for name, a in self.rows.items()}
        np.savez(path, **arrays)
