"""The dashboard's configuration (no heavy imports: the CLI builds it)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rabic_contract.errors import ParameterError
from rabic_contract.keys import validate_robot_id
from rabic_contract.zenoh_config import ZenohOptions

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
TIME_WINDOWS_S = (5.0, 10.0, 30.0, 60.0)
"""Plot time windows offered in the page [s]; the history kept covers the longest."""


@dataclass(frozen=True, slots=True)
class DashboardConfig:
    """How the dashboard runs.

    Attributes:
        robot_id: robot shown first; ``None``: the first one discovered.
        host: address the web server binds to (loopback by default; see docs/dashboard.md
            for exposing it).
        port: web server port; 0 = any free port (the bound port is printed).
        zenoh: Zenoh session options.
        stale_after_s: a stream silent this long is shown as stale [s].
        scene_hz: rate of the update loop [Hz]: it takes the newest ``state`` (the decimated
            view of the 1 kHz stream) and poses the 3D robot every round; the tracking
            plots refresh at half this rate, the torque, health and adaptive panels at a
            quarter (see :meth:`dashboard.app.DashboardApp.step`).
        history_s: history kept per stream [s].
        plot_points: at most this many points per plotted series (older ones decimated).
    """

    robot_id: str | None = None
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    stale_after_s: float = 0.5
    scene_hz: float = 20.0
    history_s: float = max(TIME_WINDOWS_S)
    plot_points: int = 200

    def __post_init__(self) -> None:
        if self.robot_id is not None:
            validate_robot_id(self.robot_id)
        if not self.host:
            raise ParameterError("host", "is empty", "an address such as 127.0.0.1 or 0.0.0.0")
        if not 0 <= self.port <= 65535:
            raise ParameterError("port", f"got {self.port}", "0 (any free port) to 65535")
        _positive("stale_after_s", self.stale_after_s, "a time > 0 [s]")
        _positive("history_s", self.history_s, "a time > 0 [s]")
        if not 2 <= self.scene_hz <= 50:
            raise ParameterError(
                "scene_hz", f"got {self.scene_hz}", "2 <= rate <= 50 [Hz] (state view <= 50 Hz)"
            )
        if self.plot_points < 10:
            raise ParameterError("plot_points", f"got {self.plot_points}", "at least 10")


def _positive(name: str, value: float, allowed: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ParameterError(name, f"got {value!r}", allowed)
