"""summary.md: A vs B per mass and C vs D."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _f(v: Any, fmt: str = "{:.2f}") -> str:
    return "–" if v is None else fmt.format(v)


def write_summary(results: list[dict[str, Any]], path: Path) -> Path:
    """Write the comparison tables; return the path."""
    by = {m["scenario"]: m for m in results}
    lines = ["# Scenario summary", ""]
    lines += [
        "## A (PD) vs B (RABIC) on the WMM",
        "",
        "| mass [kg] | ctrl | impact [s] | peak F [N] | post-impact mean F [N] | final F [N] | "
        "max tilt [°] | toppled | box moved [m] | RMS dτ [Nm/step] | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a, b in (("A.1", "B.1"), ("A.2", "B.2"), ("A.3", "B.3")):
        for name in (a, b):
            m = by.get(name)
            if m is None:
                continue
            lines.append(
                f"| {m['box_mass_kg']} | {name} {m['controller']} | {_f(m['impact_time_s'], '{:.3f}')} | "
                f"{_f(m['peak_contact_force_N'], '{:.1f}')} | "
                f"{_f(m['post_impact_mean_force_N'], '{:.1f}')} | "
                f"{_f(m['final_contact_force_N'], '{:.1f}')} | {_f(m['box_max_tilt_deg'], '{:.1f}')} | "
                f"{m['box_toppled']} | {_f(m['box_displacement_m'], '{:.3f}')} | "
                f"{_f(m['rms_torque_rate_Nm_per_step'], '{:.4f}')} | {m['wall_s']:.2f} |"
            )
    lines += [
        "",
        "## C (PD) vs D (RABIC) on the FR3",
        "",
        "| ctrl | joint-1 peak τext [Nm] | at [s] | joint-1 mean abs τext 1 s after peak [Nm] | "
        "box moved [m] | RMS θr−θ joint 1 [rad] | RMS dτ [Nm/step] | wall [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in ("C", "D"):
        m = by.get(name)
        if m is None:
            continue
        lines.append(
            f"| {name} {m['controller']} | {m['signed_peak_tau_ext_Nm'][0]:.3f} | "
            f"{m['peak_abs_tau_ext_time_s'][0]:.2f} | {m['post_peak_mean_abs_tau_ext_Nm'][0]:.3f} | "
            f"{_f(m['box_displacement_m'], '{:.3f}')} | {m['tracking_rms_rad']['ref'][0]:.4f} | "
            f"{m['rms_torque_rate_Nm_per_step']:.4f} | {m['wall_s']:.2f} |"
        )
    lines.append("")
    path.write_text("\n".join(lines))
    return path
