"""One FR3 through pylibfranka: idle reads, the torque-control cycle, error recovery.

The only module that imports pylibfranka, and only in :class:`FrankaRobot` (so the rest
of the bridge, its CLI and its tests import without it). It converts libfranka's robot
state into the contract's :class:`~rabic_contract.robot.RobotState` and libfranka's
exceptions into the project's (:class:`RobotFault`, :class:`RobotConnectionLost`).

Facts of pylibfranka 0.21.3 this relies on (measured; see docs/franka.md):
- ``Robot(ip, RealtimeConfig.kEnforce)`` raises ``RealtimeException`` on a kernel without
  real-time capabilities; ``kIgnore`` connects anyway.
- ``Robot.read_once()`` / ``ActiveControlBase.readOnce()`` block until the next state
  (1 kHz) *holding the interpreter lock*; ``readOnce`` raises ``NetworkException``
  ("UDP receive: Timeout") after 1 s without a state, ``ControlException`` when the robot
  aborts the motion (reflex).
- ``writeOnce(Torques)`` raises ``ValueError`` on a non-finite torque (the bridge never
  sends one); ``Torques.motion_finished = True`` ends the motion cleanly.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from franka_bridge.config import (
    REALTIME_ENFORCE,
    REALTIME_IGNORE,
    TAU_EXT_ZERO,
    BridgeConfig,
)
from rabic_contract import fr3 as fr3_model
from rabic_contract.errors import RabicError, RobotUnavailable
from rabic_contract.robot import RobotMeta, RobotState, model_hash

log = logging.getLogger("rabic.franka")

# Robot modes of libfranka, as the bridge names them.
ROBOT_MODE_NAMES = {
    0: "other",
    1: "idle",
    2: "move",
    3: "guiding",
    4: "reflex",
    5: "user_stopped",
    6: "automatic_error_recovery",
}


class FrankaError(RabicError):
    """Base of the bridge's libfranka errors."""


class FrankaMissing(FrankaError, ImportError):
    """pylibfranka is not installed."""


class RealtimeUnavailable(FrankaError, RuntimeError):
    """libfranka refused ``RealtimeConfig.kEnforce`` and no fall-back was allowed."""


class RobotFault(FrankaError, RuntimeError):
    """libfranka ended or refused a motion (reflex, robot error, invalid operation).

    Attributes:
        reason: short reason for ``health.reflex_reason`` (libfranka's error names, e.g.
            ``joint_velocity_violation``, or the exception's class).
    """

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


class RobotConnectionLost(FrankaError, ConnectionError):
    """No state from the robot (libfranka ``NetworkException``)."""


def import_pylibfranka() -> Any:
    """pylibfranka, or a clear error saying how to install it."""
    try:
        import pylibfranka
    except ImportError as exc:
        raise FrankaMissing(
            f"the FR3 bridge needs pylibfranka ({exc}); install it with: pip install 'rabic-hil[franka]'"
        ) from None
    return pylibfranka


def fr3_meta(robot_id: str, scene: str) -> RobotMeta:
    """The FR3's ``meta``: model ``fr3`` (the controller picks the FR3 trajectories and
    parameters), the current FR3 limits, 1 kHz, gravity compensated by the robot."""
    n = fr3_model.N_JOINTS
    rate = (float(fr3_model.TAU_RATE_MAX_Nm_per_s),) * n
    desc = repr(
        (
            "libfranka-fr3",
            fr3_model.TAU_MAX_Nm,
            rate,
            fr3_model.Q_MIN_rad,
            fr3_model.Q_MAX_rad,
            fr3_model.DQ_MAX_rad_per_s,
        )
    )
    return RobotMeta(
        robot_id=robot_id,
        model="fr3",
        joint_names=fr3_model.JOINT_NAMES,
        tau_max_Nm=fr3_model.TAU_MAX_Nm,
        tau_rate_max_Nm_per_s=rate,
        q_min_rad=fr3_model.Q_MIN_rad,
        q_max_rad=fr3_model.Q_MAX_rad,
        dq_max_rad_per_s=fr3_model.DQ_MAX_rad_per_s,
        period_ns=1_000_000,
        gravity_compensated=True,
        model_hash=model_hash(desc),
        scene=scene,
    )


def error_names(errors: Any) -> str:
    """libfranka's ``Errors`` as comma-separated names (``""``: none)."""
    text = str(errors).strip()
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
    return ",".join(p.strip().strip("\"'") for p in text.split(",") if p.strip().strip("\"'"))


class FrankaRobot:
    """An FR3 (or franky-sim) through pylibfranka.

    Attributes:
        meta: the robot's description (:func:`fr3_meta`).
        state: the last state read, in the contract's form (owned, overwritten each read;
            ``tau_cmd_Nm`` holds libfranka's ``tau_J_d``).
        raw: the last pylibfranka ``RobotState`` read (for recording).
        robot_mode: libfranka's robot mode of the last state (:data:`ROBOT_MODE_NAMES`).
        robot_time_s: the robot's clock of the last state [s].
        robot_dt_s: robot time since the previous state [s] (> 1 ms: cycles were lost).
        realtime: the ``RealtimeConfig`` in use (``"kEnforce"`` or ``"kIgnore"``).
    """

    def __init__(self, cfg: BridgeConfig) -> None:
        """Connect and configure the collision behaviour.

        Raises:
            FrankaMissing: pylibfranka is not installed.
            RealtimeUnavailable: ``--realtime-config enforce`` on a kernel libfranka refuses.
            RobotUnavailable: the robot did not answer.
        """
        self._pf = import_pylibfranka()
        self.cfg = cfg
        self.meta = fr3_meta(cfg.robot_id, cfg.scene)
        n = self.meta.dof
        self.state = RobotState(dof=n)
        self._zero_ext = cfg.tau_ext_source == TAU_EXT_ZERO
        self.raw: Any = None
        self.robot_mode = "other"
        self.robot_time_s = 0.0
        self.robot_dt_s = 0.0
        self.realtime = ""
        self._robot: Any = None
        self._ctl: Any = None
        self._force = np.zeros(6)
        self._pose = np.zeros(16)
        self._warned_ext = False
        self.connect()

    # --- connection -------------------------------------------------------------------
    def connect(self) -> None:
        """(Re)connect to the robot and set the collision behaviour."""
        pf = self._pf
        cfg = self.cfg
        self._ctl = None
        self._robot = None
        try:
            self._robot = self._open(pf, cfg)
            c = cfg.collision
            self._robot.set_collision_behavior(
                list(c.lower_torque_Nm), list(c.upper_torque_Nm), list(c.lower_force_N), list(c.upper_force_N)
            )
        except pf.NetworkException as exc:
            self._robot = None
            raise RobotUnavailable(
                f"no FR3 at {cfg.robot_ip} ({exc}): check the cable and the address, that the "
                "robot's brakes are open and FCI is activated in Desk"
            ) from None
        except (pf.CommandException, pf.ControlException, pf.InvalidOperationException) as exc:
            self._robot = None
            raise RobotUnavailable(f"the FR3 at {cfg.robot_ip} refused the set-up: {exc}") from None

    def _open(self, pf: Any, cfg: BridgeConfig) -> Any:
        if cfg.realtime_config == REALTIME_IGNORE:
            log.warning(
                "real time: RealtimeConfig.kIgnore as asked (--realtime-config ignore): no "
                "real-time guarantees; expect lost cycles under load"
            )
            self.realtime = "kIgnore"
            return pf.Robot(cfg.robot_ip, pf.RealtimeConfig.kIgnore)
        try:
            robot = pf.Robot(cfg.robot_ip, pf.RealtimeConfig.kEnforce)
        except pf.RealtimeException as exc:
            if cfg.realtime_config == REALTIME_ENFORCE:
                raise RealtimeUnavailable(
                    f"libfranka refused RealtimeConfig.kEnforce ({exc}); run on a PREEMPT_RT kernel "
                    "with real-time priority allowed, or pass --realtime-config ignore (or auto)"
                ) from None
            log.warning(
                "real time: libfranka refused RealtimeConfig.kEnforce (%s); FALLING BACK to "
                "RealtimeConfig.kIgnore: no real-time guarantees, expect lost cycles under load "
                "(on a real FR3 use a PREEMPT_RT kernel, see docs/franka.md)",
                exc,
            )
            self.realtime = "kIgnore"
            return pf.Robot(cfg.robot_ip, pf.RealtimeConfig.kIgnore)
        self.realtime = "kEnforce"
        log.info("real time: RealtimeConfig.kEnforce")
        return robot

    @property
    def in_motion(self) -> bool:
        """A torque-control motion is running."""
        return self._ctl is not None

    # --- the cycle --------------------------------------------------------------------
    def read(self) -> RobotState:
        """Block until the next state (1 kHz) and convert it into :attr:`state`.

        Raises:
            RobotFault: the robot aborted the running motion.
            RobotConnectionLost: no state for 1 s (libfranka's UDP timeout).
        """
        pf = self._pf
        robot = self._robot
        if robot is None:
            raise RobotConnectionLost("not connected")
        try:
            if self._ctl is not None:
                raw, _ = self._ctl.readOnce()
            else:
                raw = robot.read_once()
        except pf.NetworkException as exc:
            self._ctl = None
            raise RobotConnectionLost(str(exc)) from None
        except (pf.ControlException, pf.CommandException, pf.InvalidOperationException) as exc:
            self._ctl = None
            raise self._fault(exc) from None
        self._convert(raw)
        return self.state

    def _convert(self, raw: Any) -> None:
        s = self.state
        self.raw = raw
        s.q_rad[:] = raw.q
        s.dq_rad_per_s[:] = raw.dq
        s.tau_measured_Nm[:] = raw.tau_J
        s.tau_cmd_Nm[:] = raw.tau_J_d
        if self._zero_ext:
            s.tau_ext_Nm.fill(0.0)
        else:
            s.tau_ext_Nm[:] = raw.tau_ext_hat_filtered
            if not self._warned_ext and np.array_equal(s.tau_ext_Nm, s.tau_measured_Nm):
                self._warned_ext = True
                log.warning(
                    "the robot's tau_ext_hat_filtered equals tau_J (gravity included): it is no "
                    "external-torque estimate (franky-sim 1.0.4 does this); a controller driven "
                    "by it will push against gravity - pass --tau-ext zero for such a robot"
                )
        self._pose[:] = raw.O_T_EE
        s.pose_ee = self._pose
        self._force[:] = raw.O_F_ext_hat_K
        s.contact_force_N = float(math.sqrt(self._force[0] ** 2 + self._force[1] ** 2 + self._force[2] ** 2))
        rate = float(raw.control_command_success_rate)
        s.success_rate = min(1.0, max(0.0, rate)) if math.isfinite(rate) else 0.0
        self.robot_mode = ROBOT_MODE_NAMES.get(int(raw.robot_mode), "other")
        t = float(raw.time.to_sec())
        self.robot_dt_s = t - self.robot_time_s
        self.robot_time_s = t

    def start(self) -> None:
        """Start torque control (the next reads are the motion's cycles).

        Raises:
            RobotFault: the robot refused (e.g. it is in a reflex).
            RobotConnectionLost: the robot stopped answering.
        """
        pf = self._pf
        try:
            self._ctl = self._robot.start_torque_control()
        except pf.NetworkException as exc:
            self._ctl = None
            raise RobotConnectionLost(str(exc)) from None
        except (pf.ControlException, pf.CommandException, pf.InvalidOperationException) as exc:
            self._ctl = None
            raise self._fault(exc) from None

    def write(self, tau_Nm: np.ndarray, *, finish: bool = False) -> None:
        """Send user torque ``tau_Nm`` [Nm] (shaped by the caller: finite, within limits);
        with ``finish`` the motion ends (``motion_finished``).

        Raises:
            RobotFault: libfranka refused the command.
            RobotConnectionLost: the robot stopped answering.
        """
        pf = self._pf
        ctl = self._ctl
        if ctl is None:
            return
        cmd = pf.Torques(tau_Nm.tolist())
        if finish:
            cmd.motion_finished = True
            self._ctl = None
        try:
            ctl.writeOnce(cmd)
        except pf.NetworkException as exc:
            self._ctl = None
            raise RobotConnectionLost(str(exc)) from None
        except (pf.ControlException, pf.CommandException, pf.InvalidOperationException, ValueError) as exc:
            self._ctl = None
            raise self._fault(exc) from None

    def abort(self) -> None:
        """Forget the running motion (libfranka cancels it)."""
        self._ctl = None

    def _fault(self, exc: BaseException) -> RobotFault:
        """libfranka's error names: from the message ("... aborted by reflex! [\"name\"]"),
        else from the last state, else the exception's class."""
        text = str(exc)
        names = error_names(text[text.rindex("[") :]) if "[" in text and text.rstrip().endswith("]") else ""
        raw = self.raw
        if not names and raw is not None:
            names = error_names(raw.last_motion_errors) or error_names(raw.current_errors)
        return RobotFault(names or type(exc).__name__, text)

    def errors(self) -> str:
        """The robot's current and last-motion errors of the last state (names)."""
        raw = self.raw
        if raw is None:
            return ""
        cur, last = error_names(raw.current_errors), error_names(raw.last_motion_errors)
        return ",".join(p for p in (cur, last) if p)

    def recover(self) -> None:
        """libfranka's automatic error recovery (only ever on an explicit ``recover``).

        Raises:
            RobotFault: the robot refused (e.g. the error persists).
            RobotConnectionLost: the robot stopped answering.
        """
        pf = self._pf
        self._ctl = None
        try:
            self._robot.automatic_error_recovery()
        except pf.NetworkException as exc:
            raise RobotConnectionLost(str(exc)) from None
        except (pf.ControlException, pf.CommandException, pf.InvalidOperationException) as exc:
            raise RobotFault(type(exc).__name__, str(exc)) from None

    def close(self) -> None:
        """Finish a running motion (zero torque) and disconnect."""
        if self._ctl is not None:
            try:
                self.write(np.zeros(self.meta.dof), finish=True)
            except FrankaError as exc:
                log.warning("could not finish the motion at close: %s", exc)
        self._ctl = None
        self._robot = None
