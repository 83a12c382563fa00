"""A controller's telemetry message: copies of its signals at one state (sent at <= 50 Hz,
so copies are fine). Shared by the controller process and by the FR3 bridge's in-process
controller, so the dashboard and the recorder see the same stream from either."""

from __future__ import annotations

import time

import numpy as np

from controller_service.base import Controller
from rabic_contract.messages import TelemetryMsg

# telemetry field <- controller signal (Controller.signals()); absent signals are sent as None
_TELEMETRY_OPTIONAL = {
    "theta_r_rad": "theta_r",
    "xi1": "xi1",
    "xi2": "xi2",
    "z": "z",
    "phi_hat": "phi_hat",
    "psi_hat": "psi_hat",
}


def telemetry_of(ctrl: Controller, controller_id: str, seq: int, tick: int, time_s: float) -> TelemetryMsg:
    """The telemetry of ``ctrl`` after its tick at ``(tick, time_s)``, numbered ``seq``."""
    sig = ctrl.signals()

    def copy(name: str) -> np.ndarray | None:
        v = sig.get(name)
        return None if v is None else np.array(v, dtype=np.float64)

    return TelemetryMsg(
        controller_id=controller_id,
        seq=seq,
        t_send_ns=time.monotonic_ns(),
        controller=ctrl.kind,
        params_name=ctrl.params_name,
        tick=tick,
        time_s=time_s,
        theta_d_rad=np.array(sig["theta_d"], dtype=np.float64),
        e_rad=np.array(sig["e"], dtype=np.float64),
        tau_Nm=np.array(sig["tau"], dtype=np.float64),
        **{field_name: copy(signal) for field_name, signal in _TELEMETRY_OPTIONAL.items()},
    )


def telemetry_every(period_s: float, hz: float) -> int:
    """Every how many ticks of ``period_s`` telemetry is sent at ``hz`` (at most 50 Hz)."""
    return max(1, round(1.0 / (period_s * min(hz, 50.0))))
