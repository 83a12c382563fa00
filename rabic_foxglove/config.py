"""The configuration of `rabic foxglove` (no foxglove-sdk import: the CLI parser uses it)."""

from __future__ import annotations

from dataclasses import dataclass, field

from rabic_contract.errors import ParameterError
from rabic_contract.keys import validate_robot_id
from rabic_contract.zenoh_config import ZenohOptions

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


@dataclass(frozen=True, slots=True)
class FoxgloveConfig:
    """What `rabic foxglove` was asked to do.

    Attributes:
        robot_id: serve only this robot; None: every robot discovered.
        host: address to bind (``127.0.0.1``: this machine only).
        port: WebSocket port; 0 = any free port (the bound one is printed).
        rate_hz: how often the rings are drained [Hz] (every monitored state is sent,
            whatever the rate; a lower rate sends them in larger batches).
        zenoh: how to open the session.
    """

    robot_id: str | None = None
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    rate_hz: float = 50.0
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)

    def __post_init__(self) -> None:
        if self.robot_id is not None:
            validate_robot_id(self.robot_id)
        if not 0 <= self.port <= 65535:
            raise ParameterError("port", f"got {self.port}", "0 (any free port) to 65535")
        if not 1.0 <= self.rate_hz <= 200.0:
            raise ParameterError("rate", f"got {self.rate_hz}", "1 to 200 [Hz]")
