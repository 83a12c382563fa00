"""Scenario metrics (metrics.json) computed from a :class:`RunLog`."""

from __future__ import annotations

from typing import Any

import numpy as np

from rabic_scenarios.runlog import RunLog

CONTACT_THRESHOLD_N = 1.0  # contact force above this marks the impact
POST_WINDOW_S = 1.0  # window after a peak
FINAL_WINDOW_S = 0.5  # window at the end of the run
TOPPLE_TILT_DEG = 45.0


def _window(t: np.ndarray, start_s: float, length_s: float) -> slice:
    i0 = int(np.searchsorted(t, start_s, side="left"))
    i1 = int(np.searchsorted(t, start_s + length_s, side="right"))
    return slice(i0, max(i1, i0 + 1))


def _r(x: float) -> float:
    return float(round(float(x), 9))


def _rl(x: np.ndarray) -> list[float]:
    return [_r(v) for v in np.asarray(x).ravel()]


def compute_metrics(log: RunLog, dt_s: float) -> dict[str, Any]:
    """The physical outcome metrics of one run (no identification fields)."""
    t = log.t_s
    f = log.contact_force
    out: dict[str, Any] = {"steps": int(log.steps), "duration_s": _r(log.steps * dt_s)}
    in_contact = np.flatnonzero(f > CONTACT_THRESHOLD_N)
    if in_contact.size:
        k_peak = int(np.argmax(f))
        t_peak = float(t[k_peak])
        out["impact_time_s"] = _r(t[in_contact[0]])
        out["peak_contact_force_N"] = _r(f[k_peak])
        out["peak_time_s"] = _r(t_peak)
        out["post_impact_mean_force_N"] = _r(f[_window(t, t_peak, POST_WINDOW_S)].mean())
    else:
        out["impact_time_s"] = None
        out["peak_contact_force_N"] = 0.0
        out["peak_time_s"] = None
        out["post_impact_mean_force_N"] = 0.0
    final = slice(max(0, log.steps - round(FINAL_WINDOW_S / dt_s)), log.steps)
    out["final_contact_force_N"] = _r(f[final].mean())
    abs_ext = np.abs(log.tau_ext)
    out["peak_abs_tau_ext_Nm"] = _rl(abs_ext.max(axis=0))
    out["final_abs_tau_ext_Nm"] = _rl(abs_ext[final].mean(axis=0))
    post_peak = []
    peak_time = []
    for j in range(log.dof):
        kj = int(np.argmax(abs_ext[:, j]))
        peak_time.append(_r(t[kj]))
        post_peak.append(_r(abs_ext[_window(t, float(t[kj]), POST_WINDOW_S), j].mean()))
    out["peak_abs_tau_ext_time_s"] = peak_time
    out["post_peak_mean_abs_tau_ext_Nm"] = post_peak
    out["signed_peak_tau_ext_Nm"] = _rl(log.tau_ext[np.argmax(abs_ext, axis=0), np.arange(log.dof)])
    d_tau = np.diff(log.tau_applied, axis=0)
    out["rms_torque_rate_Nm_per_step"] = _r(np.sqrt(np.mean(d_tau**2))) if d_tau.size else 0.0
    out["peak_abs_tau_Nm"] = _rl(np.abs(log.tau_applied).max(axis=0))
    out["torque_limited_steps"] = int(log.torque_limited.sum())
    out["tracking_rms_rad"] = {
        "ref": _rl(np.sqrt(np.mean((log.theta_r - log.q) ** 2, axis=0))),
        "desired": _rl(np.sqrt(np.mean((log.theta_d - log.q) ** 2, axis=0))),
    }
    scene = log.scene
    if scene and "box_tilt_deg" in scene[0]:
        tilt = np.array([s["box_tilt_deg"] for s in scene])
        on_support = np.array([bool(s["box_on_support"]) for s in scene])
        disp = np.array([s["box_displacement_m"] for s in scene])
        out["box_max_tilt_deg"] = _r(tilt.max())
        out["box_toppled"] = bool(tilt.max() > TOPPLE_TILT_DEG or not on_support.all())
        out["box_displacement_m"] = _r(disp[-1])
        out["box_max_displacement_m"] = _r(disp.max())
    else:
        out["box_max_tilt_deg"] = None
        out["box_toppled"] = None
        out["box_displacement_m"] = None
        out["box_max_displacement_m"] = None
    finite = all(
        np.all(np.isfinite(getattr(log, name)))
        for name in (
            "q",
            "dq",
            "tau_cmd",
            "tau_applied",
            "tau_ext",
            "theta_r",
            "phi_hat",
            "psi_hat",
        )
    )
    out["all_finite"] = bool(finite)
    return out
