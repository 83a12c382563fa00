"""summary.md: A vs B per mass, C vs D, and the paper's claims judged on these runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rabic_scenarios.claims import evaluate


def _f(v: Any, fmt: str = "{:.2f}") -> str:
    return "–" if v is None else fmt.format(v)


def _windows(m: dict[str, Any], n: int = 6) -> str:
    w = m.get("force_windows_N") or []
    return ", ".join(f"{x['mean']:.0f}" for x in w[:n]) + (", …" if len(w) > n else "")


def _limited(m: dict[str, Any]) -> str:
    names = m.get("joint_names") or []
    lim = m.get("torque_limited_steps") or []
    parts = [
        f"{n.replace('fr3_joint', 'j').replace('wheel_', '')} {c}"
        for n, c in zip(names, lim, strict=False)
        if c
    ]
    return ", ".join(parts) or "0"


def wmm_rows(by: dict[str, dict[str, Any]]) -> list[str]:
    """The A/B table (markdown rows, header first)."""
    lines = [
        "| mass [kg] | run | impact [s] | impact peak F [N] | 0.5 s window means from impact + 0.1 s [N] | "
        "mean [+0.1, +1.1] s [N] | mean [+1.1, +2.1] s [N] | max after +0.2 s [N] | last 1 s [N] | "
        "toppled | box moved [m] | torque-limited steps | max abs φ̂ / ψ̂ |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a, b in (("A.1", "B.1"), ("A.2", "B.2"), ("A.3", "B.3")):
        for name in (a, b):
            m = by.get(name)
            if m is None:
                continue
            amax = m.get("adaptive_max_abs") or {}
            adapt = (
                f"{max(amax['phi_hat']):.1f} / {max(amax['psi_hat']):.2f}"
                if m.get("controller") == "rabic" and amax
                else "–"
            )
            lines.append(
                f"| {m['box_mass_kg']} | {name} {m['controller'].upper()} | "
                f"{_f(m['impact_time_s'], '{:.3f}')} | "
                f"{_f(m['impact_peak_force_N'], '{:.0f}')} | {_windows(m)} | "
                f"{_f(m['post_impact_mean_force_N'], '{:.0f}')} | "
                f"{_f(m['second_post_impact_mean_force_N'], '{:.0f}')} | "
                f"{_f(m['post_impact_max_force_N'], '{:.0f}')} | {_f(m['last_1s_mean_force_N'], '{:.0f}')} | "
                f"{'yes' if m['box_toppled'] else 'no'} | {_f(m['box_displacement_m'], '{:.3f}')} | "
                f"{_limited(m)} | {adapt} |"
            )
    return lines


def fr3_rows(by: dict[str, dict[str, Any]]) -> list[str]:
    """The C/D table (markdown rows, header first)."""
    lines = [
        "| run | first contact [s] | joint-1 peak τext [Nm] | at [s] | "
        "mean abs τext,1 [peak + 0.5, peak + 3] s [Nm] | box moved [mm] | RMS θr−θ joint 1 [rad] | "
        "RMS dτ [Nm/step] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in ("C", "D"):
        m = by.get(name)
        if m is None:
            continue
        peak = m["peak_abs_tau_ext_Nm"][0]
        settled = m["tau_ext_settled_mean_abs_Nm"][0]
        ratio = f" ({settled / peak:.0%})" if peak else ""
        moved = None if m["box_displacement_m"] is None else 1000 * m["box_displacement_m"]
        lines.append(
            f"| {name} {m['controller'].upper()} | {_f(m['impact_time_s'], '{:.2f}')} | "
            f"{m['signed_peak_tau_ext_Nm'][0]:.2f} | {m['peak_abs_tau_ext_time_s'][0]:.2f} | "
            f"{settled:.2f}{ratio} | {_f(moved, '{:.1f}')} | {m['tracking_rms_rad']['ref'][0]:.4f} | "
            f"{m['rms_torque_rate_Nm_per_step']:.4f} |"
        )
    return lines


def write_summary(results: list[dict[str, Any]], path: Path) -> Path:
    """Write the comparison tables and the claims; return the path."""
    by = {m["scenario"] + ("-free" if m.get("no_obstacle") else ""): m for m in results}
    lines = ["# Scenario summary", "", "## A (PD) vs B (RABIC) on the WMM", "", *wmm_rows(by)]
    lines += ["", "## C (PD) vs D (RABIC) on the FR3", "", *fr3_rows(by)]
    claims = evaluate(by)
    if claims:
        lines += ["", "## The paper's claims (rabic_scenarios/claims.py)", ""]
        lines += [f"- {c.text()}" for c in claims]
    lines.append("")
    path.write_text("\n".join(lines))
    return path
