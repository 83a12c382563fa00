"""Scenario metrics (metrics.json) computed from a :class:`RunLog`.

Force figures are measured from the impact, the first step at which the robot–environment
contact force exceeds :data:`CONTACT_THRESHOLD_N` (``impact_time_s``):

=================================  ================================================================
key                                window (t_i = impact time)
=================================  ================================================================
``impact_peak_force_N``            max over [t_i, t_i + 0.1 s]
``force_windows_N``                mean and max per 0.5 s window from t_i + 0.1 s to the end
``post_impact_mean_force_N``       mean over [t_i + 0.1, t_i + 1.1] s
``second_post_impact_mean_force_N``  mean over [t_i + 1.1, t_i + 2.1] s
``post_impact_mean_force_to_end_N``  mean over [t_i + 0.1 s, end]
``post_impact_max_force_N``        max over [t_i + 0.2 s, end]
``last_1s_mean_force_N``           mean over the last 1 s
``final_contact_force_N``          mean over the last 0.5 s
=================================  ================================================================

and the same for ``|τext|`` per joint (``tau_ext_*``), plus, per joint, the mean of
``|τext|`` over [peak + 0.5, peak + 3] s after that joint's own ``|τext|`` peak
(``tau_ext_settled_mean_abs_Nm``).

Metrics version 2 (``metrics_version``) changed the meaning of two keys of version 1, which
live on under new names: ``post_impact_mean_force_N`` was the mean over the 1 s after the
*overall* force peak (now ``post_peak_mean_force_N``), and ``torque_limited_steps`` was one
count of the robot's own ``torque_limited`` flag (now ``robot_torque_limited_flag_steps``;
it reads 0 when the controller already clipped). ``torque_limited_steps`` now counts, per
joint, the steps at which the controller's limiter changed the command or the robot applied
something else than the command it received.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rabic_scenarios.runlog import RunLog

METRICS_VERSION = 2
CONTACT_THRESHOLD_N = 1.0  # contact force above this marks the impact
IMPACT_WINDOW_S = 0.1  # the impact peak: max over the first 0.1 s of contact
SETTLE_S = 0.1  # windows start 0.1 s after the impact ...
WINDOW_S = 0.5  # ... and are 0.5 s long
POST_WINDOW_S = 1.0  # the post-impact (and post-peak) means cover 1 s
MAX_AFTER_S = 0.2  # post_impact_max_force_N: max from 0.2 s after the impact
LAST_S = 1.0
FINAL_WINDOW_S = 0.5  # window at the end of the run
TAU_EXT_SETTLE_S = (0.5, 3.0)  # |τext| relaxation window after the joint's peak
TOPPLE_TILT_DEG = 45.0
LIMIT_TOL_Nm = 1e-9  # a torque within this of its limit sits at the limit

FloatArray = NDArray[np.float64]


def _window(t: FloatArray, start_s: float, length_s: float) -> slice:
    """Steps with ``start_s <= t < start_s + length_s`` (at least one step, the last if past the end)."""
    i0 = min(int(np.searchsorted(t, start_s - 1e-9, side="left")), max(len(t) - 1, 0))
    i1 = int(np.searchsorted(t, start_s + length_s - 1e-9, side="left"))
    return slice(i0, max(i1, i0 + 1))


def _from(t: FloatArray, start_s: float) -> slice:
    return slice(min(int(np.searchsorted(t, start_s - 1e-9, side="left")), max(len(t) - 1, 0)), len(t))


def _r(x: float) -> float:
    return float(round(float(x), 9))


def _rl(x: np.ndarray) -> list[float]:
    return [_r(v) for v in np.asarray(x).ravel()]


def _windows(t: FloatArray, x: FloatArray, start_s: float) -> list[dict[str, Any]]:
    """Mean and max of ``x`` (steps, ...) per :data:`WINDOW_S` window from ``start_s`` on."""
    out: list[dict[str, Any]] = []
    if t.size == 0:
        return out
    a = start_s
    end = float(t[-1])
    while a <= end + 1e-9:
        w = _window(t, a, WINDOW_S)
        if w.start >= len(t):
            break
        seg = x[w]
        mean, peak = seg.mean(axis=0), seg.max(axis=0)
        out.append(
            {
                "start_s": _r(a),
                "mean": _r(mean) if np.ndim(mean) == 0 else _rl(mean),
                "max": _r(peak) if np.ndim(peak) == 0 else _rl(peak),
            }
        )
        a += WINDOW_S
    return out


def impact_metrics(t: FloatArray, f: FloatArray, abs_ext: FloatArray, dt_s: float) -> dict[str, Any]:
    """The force figures measured from the impact (see the module table).

    Args:
        t: step times [s], shape (steps,).
        f: robot–environment contact force magnitude [N], shape (steps,).
        abs_ext: |τext| [N m], shape (steps, dof).
        dt_s: control period [s].
    """
    dof = abs_ext.shape[1]
    out: dict[str, Any] = {}
    steps = len(t)
    last = slice(max(0, steps - round(LAST_S / dt_s)), steps)
    final = slice(max(0, steps - round(FINAL_WINDOW_S / dt_s)), steps)
    out["last_1s_mean_force_N"] = _r(f[last].mean()) if steps else 0.0
    out["final_contact_force_N"] = _r(f[final].mean()) if steps else 0.0
    in_contact = np.flatnonzero(f > CONTACT_THRESHOLD_N)
    if not in_contact.size:
        out.update(
            impact_time_s=None,
            impact_peak_force_N=0.0,
            force_windows_N=[],
            post_impact_mean_force_N=0.0,
            second_post_impact_mean_force_N=0.0,
            post_impact_mean_force_to_end_N=0.0,
            post_impact_max_force_N=0.0,
            tau_ext_impact_peak_Nm=[0.0] * dof,
            tau_ext_windows_Nm=[],
            tau_ext_post_impact_mean_abs_Nm=[0.0] * dof,
            tau_ext_post_impact_max_abs_Nm=[0.0] * dof,
        )
        return out
    ti = float(t[in_contact[0]])
    impact = _window(t, ti, IMPACT_WINDOW_S)
    post = _window(t, ti + SETTLE_S, POST_WINDOW_S)
    second = _window(t, ti + SETTLE_S + POST_WINDOW_S, POST_WINDOW_S)
    after = _from(t, ti + MAX_AFTER_S)
    to_end = _from(t, ti + SETTLE_S)
    out.update(
        impact_time_s=_r(ti),
        impact_peak_force_N=_r(f[impact].max()),
        force_windows_N=_windows(t, f, ti + SETTLE_S),
        post_impact_mean_force_N=_r(f[post].mean()),
        second_post_impact_mean_force_N=_r(f[second].mean()),
        post_impact_mean_force_to_end_N=_r(f[to_end].mean()),
        post_impact_max_force_N=_r(f[after].max()),
        tau_ext_impact_peak_Nm=_rl(abs_ext[impact].max(axis=0)),
        tau_ext_windows_Nm=_windows(t, abs_ext, ti + SETTLE_S),
        tau_ext_post_impact_mean_abs_Nm=_rl(abs_ext[post].mean(axis=0)),
        tau_ext_post_impact_max_abs_Nm=_rl(abs_ext[after].max(axis=0)),
    )
    return out


def saturation_metrics(log: RunLog, tau_max_Nm: Sequence[float] | None) -> dict[str, Any]:
    """Per joint: where the torque was clipped, by whom, and where it sat at its limit.

    ``controller_limited_steps``: the controller's limiter changed its command (saturation or
    rate limit). ``robot_clipped_steps``: the robot applied, at step k + 1, something else than
    command k. ``torque_limited_steps``: either. ``torque_at_limit_steps``: the applied torque
    is within :data:`LIMIT_TOL_Nm` of ``±tau_max_Nm``.
    """
    ctrl = np.asarray(log.ctrl_limited, dtype=bool)
    robot = np.zeros_like(ctrl)
    if log.steps > 1:
        robot[:-1] = log.tau_applied[1:] != log.tau_cmd[:-1]
    out: dict[str, Any] = {
        "controller_limited_steps": [int(v) for v in ctrl.sum(axis=0)],
        "robot_clipped_steps": [int(v) for v in robot.sum(axis=0)],
        "torque_limited_steps": [int(v) for v in (ctrl | robot).sum(axis=0)],
        "robot_torque_limited_flag_steps": int(log.torque_limited.sum()),
    }
    if tau_max_Nm is not None:
        limit = np.asarray(tau_max_Nm, dtype=np.float64)
        at = np.abs(log.tau_applied) >= limit - LIMIT_TOL_Nm
        out["torque_at_limit_steps"] = [int(v) for v in at.sum(axis=0)]
    else:
        out["torque_at_limit_steps"] = None
    return out


def compute_metrics(log: RunLog, dt_s: float, tau_max_Nm: Sequence[float] | None = None) -> dict[str, Any]:
    """The physical outcome metrics of one run (no identification fields).

    Args:
        log: the per-step log.
        dt_s: control period [s].
        tau_max_Nm: the robot's torque limits [N m] per joint (for ``torque_at_limit_steps``).
    """
    t = log.t_s
    f = log.contact_force
    out: dict[str, Any] = {
        "metrics_version": METRICS_VERSION,
        "steps": int(log.steps),
        "duration_s": _r(log.steps * dt_s),
    }
    abs_ext = np.abs(log.tau_ext)
    out.update(impact_metrics(t, f, abs_ext, dt_s))
    if out["impact_time_s"] is not None:
        k_peak = int(np.argmax(f))
        out["peak_contact_force_N"] = _r(f[k_peak])
        out["peak_time_s"] = _r(t[k_peak])
        out["post_peak_mean_force_N"] = _r(f[_window(t, float(t[k_peak]), POST_WINDOW_S)].mean())
    else:
        out["peak_contact_force_N"] = 0.0
        out["peak_time_s"] = None
        out["post_peak_mean_force_N"] = 0.0
    final = slice(max(0, log.steps - round(FINAL_WINDOW_S / dt_s)), log.steps)
    out["peak_abs_tau_ext_Nm"] = _rl(abs_ext.max(axis=0))
    out["final_abs_tau_ext_Nm"] = _rl(abs_ext[final].mean(axis=0))
    post_peak, peak_time, settled = [], [], []
    for j in range(log.dof):
        kj = int(np.argmax(abs_ext[:, j]))
        tj = float(t[kj])
        peak_time.append(_r(tj))
        post_peak.append(_r(abs_ext[_window(t, tj, POST_WINDOW_S), j].mean()))
        a, b = TAU_EXT_SETTLE_S
        settled.append(_r(abs_ext[_window(t, tj + a, b - a), j].mean()))
    out["peak_abs_tau_ext_time_s"] = peak_time
    out["post_peak_mean_abs_tau_ext_Nm"] = post_peak
    out["tau_ext_settled_mean_abs_Nm"] = settled
    out["signed_peak_tau_ext_Nm"] = _rl(log.tau_ext[np.argmax(abs_ext, axis=0), np.arange(log.dof)])
    d_tau = np.diff(log.tau_applied, axis=0)
    out["rms_torque_rate_Nm_per_step"] = _r(np.sqrt(np.mean(d_tau**2))) if d_tau.size else 0.0
    out["peak_abs_tau_Nm"] = _rl(np.abs(log.tau_applied).max(axis=0))
    out.update(saturation_metrics(log, tau_max_Nm))
    out["adaptive_max_abs"] = {
        "phi_hat": _rl(np.abs(log.phi_hat).max(axis=(0, 2))) if log.steps else [0.0] * log.dof,
        "psi_hat": _rl(np.abs(log.psi_hat).max(axis=0)) if log.steps else [0.0] * log.dof,
    }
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
    if scene and "base_yaw_rad" in scene[0]:  # the WMM's base: how far the push turned it
        yaw = np.array([s["base_yaw_rad"] for s in scene])
        out["base_max_abs_yaw_rad"] = _r(np.abs(yaw).max())
        out["base_final_pos_m"] = _rl(np.asarray(scene[-1]["base_pos_m"][:2]))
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
