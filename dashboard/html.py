"""HTML fragments of the page (pure string building; viser shows them with ``add_html``).

Every fragment carries ``data-*`` attributes with its machine-readable state (``live``/
``stale``, ``ok``/``warn``/``bad``), which the browser tests read.
"""

from __future__ import annotations

from collections.abc import Sequence
from html import escape

import numpy as np
from numpy.typing import NDArray

from dashboard.status import ABSENT, BAD, GONE, LIVE, OK, STALE, WARN, Figure, LinkState, worst

COLORS = {OK: "#2b8a3e", WARN: "#e67700", BAD: "#c92a2a"}
BACKGROUNDS = {OK: "#ebfbee", WARN: "#fff4e6", BAD: "#fff5f5"}
ROBOT_TIME_LABEL = "robot time [s]"
"""The label of each chart's last series: its rows' robot time, not drawn (the legend shows
it under the cursor; the headless browser reads a chart's progress from it)."""
PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
"""Series colours, one per joint (matplotlib's tab10)."""


def joint_labels(names: Sequence[str]) -> list[str]:
    """Short joint labels for legends: ``fr3_joint3`` → ``j3``, ``wheel_right`` → ``wheel R``."""
    out = []
    for n in names:
        if n.startswith("fr3_joint"):
            out.append("j" + n.removeprefix("fr3_joint"))
        elif n.startswith("wheel_"):
            out.append("wheel " + n.removeprefix("wheel_")[:1].upper())
        else:
            out.append(n)
    return out


def _ago(age_s: float | None) -> str:
    return "never heard" if age_s is None else f"silent for {age_s:.1f} s"


def _link_word(state: str, age_s: float | None) -> tuple[str, str]:
    """(text, level) of one link."""
    if state == LIVE:
        return "live", OK
    if state == GONE:
        return "GONE (liveliness token withdrawn)", BAD
    if state == ABSENT:
        return "no messages yet", WARN
    return f"STALE — {_ago(age_s)}", BAD


_BANNER_STYLE = (
    "padding:4px 10px;border-radius:6px;height:5.4em;box-sizing:border-box;overflow:hidden;"
    "line-height:1.5em;white-space:nowrap;text-overflow:ellipsis"
)
"""Fixed height: a banner that grows when the page turns stale would push a scroll bar
into its panel, and the narrower panel makes the browser rebuild every chart in it."""


def status_html(robot_id: str | None, link: LinkState | None, controller: str, note: str = "") -> str:
    """The banner on top of every panel: is the robot / controller heard from?

    Args:
        robot_id: the robot shown (None: none selected yet).
        link: the link state (None: no robot).
        controller: the controller as last heard of (id, kind, parameter set), or ``""``.
        note: an extra line (e.g. about the 3D model).
    """
    if robot_id is None or link is None:
        return (
            '<div class="rabic-status" data-robot="absent" data-controller="absent" '
            f'style="{_BANNER_STYLE};background:{BACKGROUNDS[WARN]};'
            f'color:{COLORS[WARN]};font-weight:600">searching for robots on the Zenoh network…</div>'
        )
    robot_text, robot_level = _link_word(link.robot, link.robot_age_s)
    ctl_text, ctl_level = _link_word(link.controller, link.controller_age_s)
    if link.controller == STALE and link.robot != LIVE:
        ctl_text += " (the robot is silent too)"
    level = worst([robot_level, ctl_level])
    headline = {OK: "LIVE", WARN: "WAITING", BAD: "STALE — plots are frozen, not live"}[level]
    ctl_name = escape(controller) if controller else "controller"
    extra = f'<div style="font-weight:400;color:#555">{escape(note)}</div>' if note else ""
    return (
        f'<div class="rabic-status" data-robot="{link.robot}" data-controller="{link.controller}" '
        f'data-level="{level}" style="{_BANNER_STYLE};'
        f'background:{BACKGROUNDS[level]};border:1px solid {COLORS[level]}">'
        f'<div style="font-weight:700;color:{COLORS[level]}">{headline}</div>'
        f"<div>robot <b>{escape(robot_id)}</b>: "
        f'<span style="color:{COLORS[robot_level]}">{escape(robot_text)}</span></div>'
        f'<div>{ctl_name}: <span style="color:{COLORS[ctl_level]}">{escape(ctl_text)}</span></div>'
        f"{extra}</div>"
    )


def health_html(figures: Sequence[Figure], stale: bool) -> str:
    """The deadline-health table, each row coloured by its level; greyed out when stale."""
    level = worst([f.level for f in figures]) if figures else WARN
    head = {OK: "OK", WARN: "WARNING", BAD: "BAD"}[level]
    cell = "white-space:nowrap;overflow:hidden;text-overflow:ellipsis;padding:1px 0"
    rows = "".join(  # one line per row: a growing table would reflow the panel's charts
        f'<tr data-key="{f.key}" data-level="{f.level}">'
        f'<td style="{cell};width:45%;padding-right:6px;color:#555">{escape(f.label)}</td>'
        f'<td style="{cell};font-weight:600;color:{COLORS[f.level]}" title="{escape(f.text)}">'
        f"{escape(f.text)}</td></tr>"
        for f in figures
    )
    stale_attr = "true" if stale else "false"
    opacity = "0.45" if stale else "1"
    banner = " (STALE: last health message shown)" if stale else ""
    return (
        f'<div class="rabic-health" data-level="{level}" data-stale="{stale_attr}" '
        f'style="opacity:{opacity};font-size:0.85em">'
        f'<div style="font-weight:700;padding:3px 6px;border-radius:4px;color:white;'
        f'background:{COLORS[level]}">deadline health: {head}{escape(banner)}</div>'
        '<table style="border-collapse:collapse;margin-top:4px;table-layout:fixed;width:100%">'
        f"{rows}</table></div>"
    )


def torque_bars_html(
    labels: Sequence[str],
    tau_Nm: NDArray[np.float64],
    tau_max_Nm: NDArray[np.float64],
    limited: bool,
) -> str:
    """Commanded torque against each joint's limit: a bar from the centre, red near the limit."""
    rows = []
    for label, tau, tmax in zip(labels, tau_Nm, tau_max_Nm, strict=True):
        frac = float(np.clip(tau / tmax, -1.0, 1.0)) if tmax > 0 else 0.0
        pct = abs(frac) * 50.0
        left = 50.0 - pct if frac < 0 else 50.0
        level = BAD if abs(frac) >= 0.95 else WARN if abs(frac) >= 0.8 else OK
        rows.append(
            f'<tr data-level="{level}"><td style="width:3.5em">{escape(label)}</td>'
            '<td style="width:100%"><div style="position:relative;height:10px;background:#eee;'
            'border-radius:3px">'
            '<div style="position:absolute;left:50%;top:0;bottom:0;width:1px;background:#999"></div>'
            f'<div style="position:absolute;left:{left:.1f}%;width:{pct:.1f}%;top:1px;bottom:1px;'
            f'background:{COLORS[level]};border-radius:2px"></div></div></td>'
            '<td style="text-align:right;white-space:nowrap;padding-left:6px">'
            f"{tau:+.1f} / {tmax:.0f} Nm</td></tr>"
        )
    flag = (
        f'<div style="color:{COLORS[BAD]};font-weight:600">the robot clipped the last command</div>'
        if limited
        else ""
    )
    return (
        f'<div class="rabic-torque" data-limited="{str(limited).lower()}" style="font-size:0.8em">'
        f'<table style="width:100%;border-collapse:collapse">{"".join(rows)}</table>{flag}</div>'
    )


def adaptive_table_html(
    labels: Sequence[str], phi_hat: NDArray[np.float64], psi_hat: NDArray[np.float64]
) -> str:
    """Current φ̂ (joints × Taylor terms) and ψ̂ as a table."""
    n_terms = phi_hat.shape[1]
    head = "".join(f"<th>φ̂[{k}]</th>" for k in range(n_terms)) + "<th>ψ̂</th>"
    body = "".join(
        f"<tr><td>{escape(label)}</td>"
        + "".join(f'<td style="text-align:right">{v:+.3f}</td>' for v in phi_hat[j])
        + f'<td style="text-align:right">{psi_hat[j]:.3f}</td></tr>'
        for j, label in enumerate(labels)
    )
    return (
        '<div class="rabic-adaptive" style="font-size:0.8em">'
        f'<table style="width:100%;border-collapse:collapse"><tr><th></th>{head}</tr>{body}</table></div>'
    )


def note_html(text: str) -> str:
    """A grey note line."""
    return f'<div style="color:#666;font-size:0.85em;padding:2px 4px">{escape(text)}</div>'
