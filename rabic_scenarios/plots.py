"""PNG plots of a run, like the paper's figures."""

from __future__ import annotations

from pathlib import Path

import matplotlib
from matplotlib.figure import Figure

from rabic_scenarios.runlog import RunLog

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def _save(fig: Figure, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_plots(log: RunLog, joint_names: list[str], title: str, out_dir: Path) -> list[Path]:
    """Write contact force, control effort, external torque, tracking error and (RABIC)
    adaptive-parameter plots; return their paths."""
    t = log.t_s
    paths: list[Path] = []

    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t, log.contact_force, color="tab:red")
    ax.set(xlabel="t [s]", ylabel="contact force [N]", title=f"{title}: contact force")
    ax.grid(alpha=0.3)
    paths.append(out_dir / "contact_force.png")
    _save(fig, paths[-1])

    for attr, ylabel, fname in (
        ("tau_applied", "τ [N m]", "control_effort.png"),
        ("tau_ext", "τ_ext [N m]", "tau_ext.png"),
    ):
        fig, ax = plt.subplots(figsize=(7, 3.5))
        data = getattr(log, attr)
        for j, name in enumerate(joint_names):
            ax.plot(t, data[:, j], label=name, lw=0.9)
        ax.set(xlabel="t [s]", ylabel=ylabel, title=f"{title}: {ylabel}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=3)
        paths.append(out_dir / fname)
        _save(fig, paths[-1])

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for j, name in enumerate(joint_names):
        axes[0].plot(t, log.theta_r[:, j] - log.q[:, j], label=name, lw=0.9)
        axes[1].plot(t, log.theta_d[:, j] - log.q[:, j], label=name, lw=0.9)
    axes[0].set(ylabel="θr − θ [rad]", title=f"{title}: tracking error")
    axes[1].set(xlabel="t [s]", ylabel="θd − θ [rad]")
    for a in axes:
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
            axes[i].grid(alpha=0.3)
        for j, name in enumerate(joint_names):
            axes[m].plot(t, log.psi_hat[:, j], label=name, lw=0.9)
        axes[m].set(xlabel="t [s]", ylabel="ψ̂")
        axes[m].grid(alpha=0.3)
        axes[0].set_title(f"{title}: adaptive parameters")
        axes[0].legend(fontsize=6, ncol=3)
        paths.append(out_dir / "adaptive_parameters.png")
        _save(fig, paths[-1])
    return paths
