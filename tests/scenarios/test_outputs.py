"""`rabic scenario run` writes metrics.json, the plots and an MCAP log of every step."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader


def test_scenario_run_writes_outputs(tmp_path: Path) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "rabic_cli.main",
            "scenario",
            "run",
            "D",
            "--duration",
            "0.3",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert "D " in out.stdout
    run = tmp_path / "D"
    m = json.loads((run / "metrics.json").read_text())
    for key in (
        "scenario", "robot", "controller", "box_mass_kg", "duration_s", "steps", "wall_s",
        "metrics_version", "impact_time_s", "impact_peak_force_N", "force_windows_N",
        "post_impact_mean_force_N", "second_post_impact_mean_force_N",
        "post_impact_mean_force_to_end_N", "post_impact_max_force_N", "last_1s_mean_force_N",
        "final_contact_force_N", "peak_contact_force_N", "post_peak_mean_force_N",
        "tau_ext_impact_peak_Nm", "tau_ext_windows_Nm", "tau_ext_post_impact_mean_abs_Nm",
        "tau_ext_post_impact_max_abs_Nm", "tau_ext_settled_mean_abs_Nm",
        "box_max_tilt_deg", "box_toppled", "box_displacement_m", "peak_abs_tau_ext_Nm",
        "final_abs_tau_ext_Nm", "rms_torque_rate_Nm_per_step", "tracking_rms_rad",
        "post_peak_mean_abs_tau_ext_Nm", "gravity_compensated", "torque_limited_steps",
        "controller_limited_steps", "robot_clipped_steps", "torque_at_limit_steps",
        "robot_torque_limited_flag_steps", "adaptive_max_abs",
    ):  # fmt: skip
        assert key in m, key
    assert m["metrics_version"] == 2
    assert len(m["torque_limited_steps"]) == 7 and len(m["torque_at_limit_steps"]) == 7
    assert set(m["adaptive_max_abs"]) == {"phi_hat", "psi_hat"}
    assert len(m["adaptive_max_abs"]["phi_hat"]) == 7
    assert m["steps"] == 300 and m["controller"] == "rabic" and m["robot"] == "fr3"
    assert set(m["tracking_rms_rad"]) == {"ref", "desired"}
    for png in ("contact_force.png", "control_effort.png", "tracking_error.png", "adaptive_parameters.png"):
        assert (run / png).stat().st_size > 1000, png
    counts: dict[str, int] = {}
    with open(run / "log.mcap", "rb") as fh:
        reader = make_reader(fh)
        for _schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/state" and counts["/state"] == 1:
                first = json.loads(message.data)
                assert len(first["q"]) == 7 and first["tick"] == 0
    assert counts["/state"] == counts["/command"] == counts["/controller"] == 300
    assert counts["/scene"] == 30


def test_scenario_list_and_unknown_name() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "rabic_cli.main", "scenario", "list"],
        capture_output=True,
        text=True,
        check=True,
    )
    names = [line.split()[0] for line in out.stdout.splitlines()]
    assert names == ["A.1", "A.2", "A.3", "B.1", "B.2", "B.3", "C", "D"]
    bad = subprocess.run(
        [sys.executable, "-m", "rabic_cli.main", "scenario", "run", "E"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "'E' is unknown" in bad.stderr and "A.1" in bad.stderr
