"""The Foxglove layout of docs/foxglove-layout.json, built with the SDK's ``foxglove.layouts``:
the robot in 3D, tracking errors, adaptive parameters, torques and deadline health.

Regenerate the file with ``python -m rabic_foxglove.layout docs/foxglove-layout.json``
(a test checks that it is up to date). The same layout works live (`rabic foxglove`) and
on recordings (`rabic record`, the scenario runs' ``log.mcap``): the topics are the same.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from rabic_foxglove.messages import RobotTopics

DEFAULT_ROBOT = "fr3"
DOF = 7
"""Joints plotted (the FR3's seven; the WMM's nine-joint plots add two lines by hand)."""


def _joints(path: str, label: str, dof: int) -> list[fl.PlotSeries]:
    return [fl.PlotSeries(value=f"{path}[{i}]", label=f"{label} {i + 1}") for i in range(dof)]


def _plot(title: str, series: list[fl.PlotSeries], y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title, config=fl.PlotConfig(paths=series, y_axis_label=y_label, show_legend=True)
    )


def layout(robot_id: str = DEFAULT_ROBOT, dof: int = DOF) -> fl.Layout:
    """The layout for one robot: 3D on the left, tabs of plots on the right."""
    t = RobotTopics.for_robot(robot_id)
    three_d = fl.ThreeDeePanel(
        title=f"{robot_id} in 3D",
        config=fl.ThreeDeeConfig(
            follow_tf=t.world_frame,
            topics={t.scene: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        ),
    )
    tracking = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                content=_plot(
                    "θr − θ (RABIC tracking error e)", _joints(f"{t.tracking}.e_r_rad", "joint", dof), "rad"
                )
            ),
            fl.SplitItem(content=_plot("θd − θ", _joints(f"{t.tracking}.e_d_rad", "joint", dof), "rad")),
        ],
    )
    adaptive = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                content=_plot("ψ̂ (robust bound)", _joints(f"{t.adaptive}.psi_hat", "joint", dof), "")
            ),
            fl.SplitItem(
                content=_plot(
                    "φ̂, first Taylor term",
                    [
                        fl.PlotSeries(value=f"{t.adaptive}.phi_hat[{i}].terms[0]", label=f"joint {i + 1}")
                        for i in range(dof)
                    ],
                    "",
                )
            ),
        ],
    )
    torques = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=_plot("τext", _joints(f"{t.torques}.tau_ext_Nm", "joint", dof), "Nm")),
            fl.SplitItem(
                content=_plot("τ commanded", _joints(f"{t.torques}.tau_cmd_Nm", "joint", dof), "Nm")
            ),
        ],
    )
    health = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                content=_plot(
                    "round trip",
                    [
                        fl.PlotSeries(value=f"{t.health}.rtt_p50_us", label="p50"),
                        fl.PlotSeries(value=f"{t.health}.rtt_p99_us", label="p99"),
                    ],
                    "µs",
                )
            ),
            fl.SplitItem(
                content=_plot(
                    "misses",
                    [
                        fl.PlotSeries(value=f"{t.health}.miss_rate", label="miss rate (since start)"),
                        fl.PlotSeries(value=f"{t.health}.success_rate", label="success rate"),
                    ],
                    "",
                )
            ),
            fl.SplitItem(
                content=fl.RawMessagesPanel(title="health", config=fl.RawMessagesConfig(topic_path=t.health))
            ),
        ],
    )
    tabs = fl.TabContainer(
        tabs=[
            fl.TabItem(title="Tracking", content=tracking),
            fl.TabItem(title="Adaptive", content=adaptive),
            fl.TabItem(title="Torque", content=torques),
            fl.TabItem(title="Health", content=health),
        ]
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=1, content=three_d), fl.SplitItem(proportion=1, content=tabs)],
        )
    )


def layout_json(robot_id: str = DEFAULT_ROBOT, dof: int = DOF) -> str:
    """The layout as indented JSON (what docs/foxglove-layout.json holds)."""
    return json.dumps(json.loads(layout(robot_id, dof).to_json()), indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    Path(sys.argv[1]).write_text(layout_json())
