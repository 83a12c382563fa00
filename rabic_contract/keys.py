"""The single source of Zenoh key expressions used by rabic-hil.

Per robot ``{robot}`` (see ``docs/protocol.md``)::

    rabic/{robot}/state       robot → controller, every tick        (put)
    rabic/{robot}/monitor     robot → viewers, every 20th state     (put)
    rabic/{robot}/command     controller → robot, every tick        (put)
    rabic/{robot}/telemetry   controller → anyone, <= 50 Hz         (put)
    rabic/{robot}/health      robot → anyone, ~10 Hz                (put)
    rabic/{robot}/meta        robot's queryable: static description (get)
    rabic/{robot}/control     control requests                      (get, or put)
    rabic/{robot}/alive       the robot's liveliness token

Discovery uses the wildcards :data:`ALL_META` and :data:`ALL_ALIVE`.
"""

from __future__ import annotations

from dataclasses import dataclass

from rabic_contract.errors import ParameterError

PREFIX = "rabic"

STATE = "state"
MONITOR = "monitor"
MONITOR_DECIMATION = 20
"""The robot puts every ``MONITOR_DECIMATION``-th ``state`` (those with ``seq % 20 == 0``:
50 Hz at 1 kHz) also on ``monitor``, byte for byte: viewers subscribe there and their
Zenoh sessions receive 50 messages a second instead of 1000."""
COMMAND = "command"
TELEMETRY = "telemetry"
HEALTH = "health"
META = "meta"
CONTROL = "control"
ALIVE = "alive"
SUFFIXES = (STATE, MONITOR, COMMAND, TELEMETRY, HEALTH, META, CONTROL, ALIVE)

ALL_META = f"{PREFIX}/*/{META}"
"""Query this to get the ``meta`` of every robot reachable."""
ALL_ALIVE = f"{PREFIX}/*/{ALIVE}"
"""Liveliness key expression matching every robot's token."""
ALL_HEALTH = f"{PREFIX}/*/{HEALTH}"
"""Subscribe to this for the health of every robot."""
ALL_KEYS = f"{PREFIX}/**"
"""Everything rabic-hil publishes (recorders, debugging)."""

_FORBIDDEN = frozenset("/*$?#")
_ALLOWED = (
    "a non-empty string without '/', '*', '$', '?', '#', whitespace or control "
    "characters, not starting with '@' (e.g. 'fr3', 'wmm-1')"
)


def validate_robot_id(robot_id: str) -> str:
    """Check that ``robot_id`` can be one chunk of a key expression.

    Args:
        robot_id: candidate robot id.

    Returns:
        ``robot_id`` unchanged.

    Raises:
        ParameterError: the id is empty or contains a forbidden character; the message
            names the character and lists what is allowed.
    """
    if not isinstance(robot_id, str):
        raise ParameterError("robot_id", f"got {type(robot_id).__name__}", _ALLOWED)
    if not robot_id:
        raise ParameterError("robot_id", "is empty", _ALLOWED)
    if robot_id.startswith("@"):
        raise ParameterError("robot_id", f"{robot_id!r} starts with '@' (reserved)", _ALLOWED)
    for ch in robot_id:
        if ch in _FORBIDDEN or ch.isspace() or not ch.isprintable():
            raise ParameterError("robot_id", f"{robot_id!r} contains {ch!r}", _ALLOWED)
    return robot_id


def robot_key(robot_id: str, suffix: str) -> str:
    """The key expression ``rabic/{robot_id}/{suffix}``.

    Args:
        robot_id: a valid robot id (see :func:`validate_robot_id`).
        suffix: one of :data:`SUFFIXES`.

    Raises:
        ParameterError: invalid robot id or unknown suffix.
    """
    validate_robot_id(robot_id)
    if suffix not in SUFFIXES:
        raise ParameterError("suffix", f"got {suffix!r}", f"one of {', '.join(SUFFIXES)}")
    return f"{PREFIX}/{robot_id}/{suffix}"


def robot_id_from_key(key: str) -> str:
    """Extract the robot id from a concrete key such as ``rabic/fr3/meta``.

    Args:
        key: a key of the form ``rabic/{robot}/{suffix}``.

    Raises:
        ParameterError: the key does not have that form.
    """
    parts = str(key).split("/")
    if len(parts) != 3 or parts[0] != PREFIX or parts[2] not in SUFFIXES:
        raise ParameterError(
            "key", f"{key!r} is not a robot key", f"'{PREFIX}/{{robot}}/{{{'|'.join(SUFFIXES)}}}'"
        )
    return validate_robot_id(parts[1])


@dataclass(frozen=True, slots=True)
class RobotKeys:
    """All key expressions of one robot.

    Attributes:
        robot_id: the robot id (validated).
        state, monitor, command, telemetry, health, meta, control, alive: the key
            expressions.
    """

    robot_id: str
    state: str
    monitor: str
    command: str
    telemetry: str
    health: str
    meta: str
    control: str
    alive: str

    @classmethod
    def for_robot(cls, robot_id: str) -> RobotKeys:
        """Build the keys of ``robot_id``.

        Raises:
            ParameterError: invalid robot id.
        """
        validate_robot_id(robot_id)
        base = f"{PREFIX}/{robot_id}"
        return cls(
            robot_id=robot_id,
            state=f"{base}/{STATE}",
            monitor=f"{base}/{MONITOR}",
            command=f"{base}/{COMMAND}",
            telemetry=f"{base}/{TELEMETRY}",
            health=f"{base}/{HEALTH}",
            meta=f"{base}/{META}",
            control=f"{base}/{CONTROL}",
            alive=f"{base}/{ALIVE}",
        )

    def __post_init__(self) -> None:
        validate_robot_id(self.robot_id)
