"""Wire message types of rabic-hil: one frozen dataclass per message kind.

Every message on the wire is a msgpack map with a schema version ``"v"``, a message
``"kind"``, a per-sender-and-key sequence number ``"seq"`` and the sender's monotonic send
time ``"t_send_ns"`` (``time.monotonic_ns()``). These classes hold the decoded content; the
byte layout, validation rules and the encoders/decoders live in :mod:`rabic_contract.codec`
and are specified in ``docs/protocol.md``.

Arrays are ``float64`` numpy arrays. Arrays produced by a decoder are read-only views of
the received bytes: copy them before modifying.
"""

from __future__ import annotations

from dataclasses import dataclass

from rabic_contract.clock import LatencySummary
from rabic_contract.robot import FloatArray, RobotMeta, RobotState

SCHEMA_VERSION = 1
"""The schema version every message carries as ``"v"``; a decoder rejects any other."""

KIND_STATE = "state"
KIND_COMMAND = "command"
KIND_TELEMETRY = "telemetry"
KIND_HEALTH = "health"
KIND_CONTROL = "control"
KIND_CONTROL_REPLY = "control_reply"
KIND_META = "meta"
KINDS = (
    KIND_STATE,
    KIND_COMMAND,
    KIND_TELEMETRY,
    KIND_HEALTH,
    KIND_CONTROL,
    KIND_CONTROL_REPLY,
    KIND_META,
)

TAU_SANITY_NM = 1.0e4
"""Any torque magnitude above this [Nm] is rejected as absurd (reason ``"range"``)."""

POSE_SIZE = 16
"""Length of a flattened 4x4 homogeneous transform (column-major, libfranka ``O_T_EE``)."""

CONTROLLER_RABIC = "rabic"
CONTROLLER_PD = "pd"
CONTROLLER_KINDS = (CONTROLLER_RABIC, CONTROLLER_PD)

VERB_ESTOP = "estop"
VERB_RECOVER = "recover"
VERB_CLAIM = "claim"
VERB_RELEASE = "release"
VERB_SWITCH_CONTROLLER = "switch_controller"
VERB_RESTART_SCENARIO = "restart_scenario"
VERBS = (
    VERB_ESTOP,
    VERB_RECOVER,
    VERB_CLAIM,
    VERB_RELEASE,
    VERB_SWITCH_CONTROLLER,
    VERB_RESTART_SCENARIO,
)
"""Control verbs. Only ``switch_controller`` takes an argument (a controller kind)."""

REFLEX_COMMUNICATION = "communication_constraints_violation"
"""Reflex reason when too many consecutive commands were missed (libfranka's name)."""
REFLEX_ESTOP = "estop"
"""Reflex reason after an ``estop`` request."""

REJECT_LEASE = "lease"
"""Robot-level rejection: a command from a controller that does not hold the lease."""
REJECT_FUTURE = "future"
"""Robot-level rejection: a command whose ``state_seq`` is ahead of the last state sent."""

REPLY_LEASE_HELD = "lease_held"
REPLY_NOT_HOLDER = "not_holder"
REPLY_NOT_IN_REFLEX = "not_in_reflex"
REPLY_UNSUPPORTED = "unsupported"
"""``control_reply.reason`` values (``""`` when ``ok``)."""

DEFAULT_LEASE_TIMEOUT_NS = 1_000_000_000
"""The emulator's lease lapse after the holder's silence [ns] (a robot setting)."""
CONSECUTIVE_MISS_LIMIT = 20
"""Consecutive missed commands that trip the communication reflex (as a real FR3)."""
SUCCESS_RATE_WINDOW = 100
"""Cycles over which ``success_rate`` (``control_command_success_rate``) is computed."""


@dataclass(frozen=True, slots=True)
class StateMsg:
    """``state``: robot → controller, every tick, on ``rabic/{robot}/state``.

    Attributes:
        robot_id: id of the sending robot.
        seq: sequence number of this state (per robot); a command answers it by ``state_seq``.
        t_send_ns: robot's ``time.monotonic_ns()`` when it sent the message [ns].
        state: the robot state (arrays of shape (dof,), ``pose_ee`` of shape (16,)).
    """

    robot_id: str
    seq: int
    t_send_ns: int
    state: RobotState

    @property
    def dof(self) -> int:
        """Number of joints."""
        return self.state.dof


@dataclass(frozen=True, slots=True)
class CommandMsg:
    """``command``: controller → robot, every tick, on ``rabic/{robot}/command``.

    Attributes:
        controller_id: id of the sending controller (must hold the robot's lease).
        seq: sequence number of this command (per controller).
        t_send_ns: controller's ``time.monotonic_ns()`` when it sent the message [ns].
        state_seq: ``seq`` of the state this command answers.
        tau_Nm: desired joint torque without gravity [Nm], shape (dof,).
    """

    controller_id: str
    seq: int
    t_send_ns: int
    state_seq: int
    tau_Nm: FloatArray

    @property
    def dof(self) -> int:
        """Number of joints."""
        return int(self.tau_Nm.shape[0])


@dataclass(frozen=True, slots=True)
class TelemetryMsg:
    """``telemetry``: controller → anyone, at most 50 Hz, on ``rabic/{robot}/telemetry``.

    Arrays have shape (dof,) unless stated. Fields marked RABIC-only are ``None`` for a PD
    controller (absent or empty on the wire).

    Attributes:
        controller_id: id of the sending controller.
        seq: sequence number (per controller).
        t_send_ns: controller's monotonic send time [ns].
        controller: controller kind, one of :data:`CONTROLLER_KINDS`.
        params_name: name of the parameter set in use (e.g. ``"B.1"``).
        tick: robot tick of the state the values were computed from.
        time_s: robot time of that state [s].
        theta_d_rad: desired joint position θd [rad].
        e_rad: tracking error [rad] (RABIC: ``θr − q``; PD: ``θd − q``).
        tau_Nm: commanded torque τ [Nm].
        theta_r_rad: RABIC-only, impedance reference θr [rad].
        xi1: RABIC-only, ξ1 = e + μ∫e [rad].
        xi2: RABIC-only, ξ2 = ė + μe [rad/s].
        z: RABIC-only, backstepping variable z = ξ2 + k1 sig^(2l−1)(ξ1) [rad/s].
        phi_hat: RABIC-only, Taylor-estimator weights φ̂, shape (dof, n_terms).
        psi_hat: RABIC-only, robust-bound estimate ψ̂ per joint.
    """

    controller_id: str
    seq: int
    t_send_ns: int
    controller: str
    params_name: str
    tick: int
    time_s: float
    theta_d_rad: FloatArray
    e_rad: FloatArray
    tau_Nm: FloatArray
    theta_r_rad: FloatArray | None = None
    xi1: FloatArray | None = None
    xi2: FloatArray | None = None
    z: FloatArray | None = None
    phi_hat: FloatArray | None = None
    psi_hat: FloatArray | None = None

    @property
    def dof(self) -> int:
        """Number of joints."""
        return int(self.tau_Nm.shape[0])

    @property
    def n_terms(self) -> int:
        """Regressor length of φ̂ (0 when ``phi_hat`` is absent)."""
        return 0 if self.phi_hat is None else int(self.phi_hat.shape[1])


@dataclass(frozen=True, slots=True)
class HealthMsg:
    """``health``: robot → anyone, about 10 Hz, on ``rabic/{robot}/health``.

    Counters count since the robot started (or since ``restart_scenario``).

    Attributes:
        robot_id: id of the sending robot.
        seq: sequence number (per robot).
        t_send_ns: robot's monotonic send time [ns].
        tick: robot tick when the message was built.
        cycles: control cycles run.
        misses: cycles in which no valid command for the current state arrived in time.
        stale: commands dropped because they answered an older state.
        rejected: commands rejected, by reason (decode reasons and ``"lease"``).
        consecutive_misses: current run of consecutive misses.
        consecutive_misses_max: longest run of consecutive misses.
        success_rate: current ``control_command_success_rate``, in [0, 1].
        success_rate_min: its minimum so far, in [0, 1].
        rtt_us: state-send → command-receive round trip [µs].
        jitter_us: tick lateness against the absolute deadline grid [µs].
        reflex: a reflex (safe stop) is active.
        reflex_reason: why (e.g. :data:`REFLEX_COMMUNICATION`), ``""`` when none.
        mode: robot mode, one of :data:`rabic_contract.robot.MODES`.
        lease_holder: controller id holding the command lease, ``""`` when free.
        success_rate_min_recent: the minimum ``success_rate`` over the cycles since the
            robot's previous health message, in [0, 1]; ``None``: not sent (optional on
            the wire). A listener at 10 Hz sees every dip with it, not only new minima.
        consecutive_misses_max_recent: the longest run of misses over the same cycles
            (a run still going at the previous message counts whole); ``None``: not sent.
    """

    robot_id: str
    seq: int
    t_send_ns: int
    tick: int
    cycles: int
    misses: int
    stale: int
    rejected: dict[str, int]
    consecutive_misses: int
    consecutive_misses_max: int
    success_rate: float
    success_rate_min: float
    rtt_us: LatencySummary
    jitter_us: LatencySummary
    reflex: bool
    reflex_reason: str
    mode: str
    lease_holder: str
    success_rate_min_recent: float | None = None
    consecutive_misses_max_recent: int | None = None

    @property
    def rejected_total(self) -> int:
        """All rejected commands."""
        return sum(self.rejected.values())

    @property
    def success_rate_low(self) -> float:
        """The lowest success rate since the robot's previous health message as far as
        this one shows it: ``success_rate_min_recent``, or the current ``success_rate``
        from a robot that does not send it."""
        recent = self.success_rate_min_recent
        return self.success_rate if recent is None else recent

    @property
    def miss_run_recent(self) -> int:
        """The longest miss run since the previous message as far as this one shows it:
        ``consecutive_misses_max_recent``, or the current run."""
        recent = self.consecutive_misses_max_recent
        return self.consecutive_misses if recent is None else recent


@dataclass(frozen=True, slots=True)
class ControlMsg:
    """``control``: operator/controller → robot (and controller), on ``rabic/{robot}/control``.

    Attributes:
        sender_id: id of the sender (for ``claim``/``release``: the controller id).
        seq: sequence number (per sender).
        t_send_ns: sender's monotonic send time [ns].
        verb: one of :data:`VERBS`.
        arg: the verb's argument: a controller kind for ``switch_controller``, else ``""``.
    """

    sender_id: str
    seq: int
    t_send_ns: int
    verb: str
    arg: str = ""


@dataclass(frozen=True, slots=True)
class ControlReply:
    """``control_reply``: the answer to a control request sent as a Zenoh query.

    Attributes:
        responder_id: id of the process that handled the verb (robot or controller id).
        seq: sequence number (per responder).
        t_send_ns: responder's monotonic send time [ns].
        request_seq: ``seq`` of the control request answered.
        verb: the verb answered.
        ok: the request was carried out.
        reason: short stable reason when not ``ok`` (e.g. ``"lease_held"``), else ``""``.
        lease_holder: lease holder after handling the request, ``""`` when free.
    """

    responder_id: str
    seq: int
    t_send_ns: int
    request_seq: int
    verb: str
    ok: bool
    reason: str = ""
    lease_holder: str = ""


@dataclass(frozen=True, slots=True)
class MetaMsg:
    """``meta``: the robot's reply on its ``rabic/{robot}/meta`` queryable.

    Attributes:
        seq: sequence number (per robot, meta replies).
        t_send_ns: robot's monotonic send time [ns].
        meta: the static robot description.
    """

    seq: int
    t_send_ns: int
    meta: RobotMeta
