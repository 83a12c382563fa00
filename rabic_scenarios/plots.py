"""PNG plots of a run, like the paper's figures, with the impact and the saturation marked."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from rabic_scenarios.metrics import CONTACT_THRESHOLD_N, IMPACT_WINDOW_S, SETTLE_S, WINDOW_S
from rabic_scenarios.runlog import RunLog

matplotlib.use("Agg")
import matplotlib.pyplot as plt

SAT_COLOR = "tab:orange"


def _save(fig: Figure, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def limited_mask(log: RunLog) -> NDArray[np.bool_]:
    """(steps, dof): the controller's limiter clipped command k, or the robot applied, at
    k + 1, something else than command k (the same count as ``torque_limited_steps``)."""
    mask = np.array(log.ctrl_limited, dtype=bool, copy=True)
    if log.steps > 1:
        mask[:-1] |= log.tau_applied[1:] != log.tau_cmd[:-1]
    return mask


def _intervals(t: NDArray[np.float64], on: NDArray[np.bool_]) -> list[tuple[float, float]]:
    """[start, end) times of the runs of True in ``on``."""
    if not on.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], on.astype(np.int8), [0]))))
    dt = float(t[1] - t[0]) if len(t) > 1 else 1e-3
    return [(float(t[a]), float(t[b - 1]) + dt) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _shade(ax: Axes, t: NDArray[np.float64], on: NDArray[np.bool_], label: str) -> None:
    for i, (a, b) in enumerate(_intervals(t, on)):
        ax.axvspan(a, b, color=SAT_COLOR, alpha=0.18, lw=0, label=label if i == 0 else None)


def _impact(ax: Axes, t: NDArray[np.float64], f: NDArray[np.float64]) -> None:
    """Mark the impact (first contact above the threshold), its 0.1 s window and the
    0.5 s window means used by the metrics."""
    hit = np.flatnonzero(f > CONTACT_THRESHOLD_N)
    if not hit.size:
        return
    ti = float(t[hit[0]])
    ax.axvline(ti, color="k", lw=0.8, ls="--", label=f"impact {ti:.3f} s")
    ax.axvspan(ti, ti + IMPACT_WINDOW_S, color="k", alpha=0.08, lw=0)
    a, xs, ys = ti + SETTLE_S, [], []
    while a < float(t[-1]):
        sel = (t >= a) & (t < a + WINDOW_S)
        if sel.any():
            xs += [a, a + WINDOW_S]
            ys += [float(f[sel].mean())] * 2
        a += WINDOW_S
    if xs:
        ax.plot(xs, ys, color="tab:blue", lw=1.2, label="0.5 s window means")


def write_plots(log: RunLog, joint_names: list[str], title: str, out_dir: Path) -> list[Path]:
    """Write contact force, control effort, external torque, tracking error and (RABIC)
    adaptive-parameter plots; return their paths.

    Shaded orange: steps at which a joint's torque was clipped (by the controller's limiter
    or by the robot); the control-effort plot has one row per joint for it.
    """
    t = log.t_s
    paths: list[Path] = []
    limited = limited_mask(log)
    any_limited: NDArray[np.bool_] = np.asarray(limited.any(axis=1), dtype=bool)

    fig, ax = plt.subplots(figsize=(7, 3))
    _shade(ax, t, any_limited, "a joint torque-limited")
    ax.plot(t, log.contact_force, color="tab:red", lw=0.9, label="contact force")
    _impact(ax, t, log.contact_force)
    ax.set(xlabel="t [s]", ylabel="contact force [N]", title=f"{title}: contact force")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="upper right")
    paths.append(out_dir / "contact_force.png")
    _save(fig, paths[-1])

    fig, (ax, ax_sat) = plt.subplots(
        2, 1, figsize=(7, 4.6), sharex=True, gridspec_kw={"height_ratios": (3, 1.2)}
    )
    for j, name in enumerate(joint_names):
        (line,) = ax.plot(t, log.tau_applied[:, j], label=name, lw=0.9)
        for a, b in _intervals(t, limited[:, j]):
            ax_sat.plot([a, b], [j, j], color=line.get_color(), lw=4, solid_capstyle="butt")
    ax.set(ylabel="τ applied [N m]", title=f"{title}: control effort")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=3)
    ax_sat.set(xlabel="t [s]", ylabel="limited", ylim=(-0.7, len(joint_names) - 0.3))
    ax_sat.set_yticks(range(len(joint_names)), [n.replace("fr3_joint", "j") for n in joint_names], fontsize=5)
    ax_sat.grid(alpha=0.3)
    paths.append(out_dir / "control_effort.png")
    _save(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(7, 3.5))
    _shade(ax, t, any_limited, "a joint torque-limited")
    for j, name in enumerate(joint_names):
        ax.plot(t, log.tau_ext[:, j], label=name, lw=0.9)
    ax.set(xlabel="t [s]", ylabel="τ_ext [N m]", title=f"{title}: τ_ext [N m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=3)
    paths.append(out_dir / "tau_ext.png")
    _save(fig, paths[-1])

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for j, name in enumerate(joint_names):
        axes[0].plot(t, log.theta_r[:, j] - log.q[:, j], label=name, lw=0.9)
        axes[1].plot(t, log.theta_d[:, j] - log.q[:, j], label=name, lw=0.9)
    axes[0].set(ylabel="θr − θ [rad]", title=f"{title}: tracking error")
    axes[1].set(xlabel="t [s]", ylabel="θd − θ [rad]")
    for a in axes:
        _shade(a, t, any_limited, "a joint torque-limited")
        a.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=3)
    paths.append(out_dir / "tracking_error.png")
    _save(fig, paths[-1])

    if log.phi_hat.any() or log.psi_hat.any():
        m = log.phi_hat.shape[2]
        fig, axes = plt.subplots(m + 1, 1, figsize=(7, 2 + 1.6 * m), sharex=True)
        for i in range(m):
            for j, name in enumerate(joint_names):
                axes[i].plot(t, log.phi_hat[:, j, i], label=name, lw=0.9)
            axes[i].set(ylabel=f"φ̂[{i}]")
        for j, name in enumerate(joint_names):
            axes[m].plot(t, log.psi_hat[:, j], label=name, lw=0.9)
        axes[m].set(xlabel="t [s]", ylabel="ψ̂")
        for a in axes:
            _shade(a, t, any_limited, "a joint torque-limited")
            a.grid(alpha=0.3)
        axes[0].set_title(f"{title}: adaptive parameters")
        axes[0].legend(fontsize=6, ncol=3)
        paths.append(out_dir / "adaptive_parameters.png")
        _save(fig, paths[-1])
    return paths
