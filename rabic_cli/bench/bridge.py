"""`rabic bench bridge`: the FR3 bridge with a controller process over Zenoh vs the same
controller computed inside the bridge's loop.

``rabic bench bridge [--seconds 20] [--json FILE]`` starts franky-sim on a free
loopback address and runs, in the same run and each on a fresh simulator:

1. ``zenoh``: ``rabic bridge franka`` and ``rabic controller --scenario D`` as separate
   processes, talking over Zenoh (the deployment path for a controller process);
2. ``inloop``: ``rabic bridge franka --controller rabic --scenario D``: the same RABIC
   controller (the paper's FR3 gains, Scenario D trajectory) computed inside the bridge's
   loop - no Zenoh in the command path (states, health and telemetry are still
   published, so the bridge's own work is the same).

Figures per run, from the bridge's cycle record: round trip = state read from libfranka
→ command ready (µs percentiles, in-time commands; the part spent converting and
publishing the state is given apart), the bridge's deadline success rate (commands in time /
cycles in motion), misses, the longest run of misses, robot cycles lost (the robot's
clock advanced more than 1 ms between two reads), libfranka's
``control_command_success_rate`` (franky-sim reports a constant 1.0), and the tracking
error to θd.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from controller_service.trajectories import paper_fr3_trajectory
from franka_bridge.record import ACTION_CODES, OUTCOME_HIT, OUTCOME_MISS, PHASE_CODES
from franka_bridge.supervisor import Action, Phase
from rabic_cli.bench.results import write_json
from rabic_contract.clock import summarize_us
from rabic_contract.proc import Child, free_port, rabic_argv


def summarize(rows: dict[str, np.ndarray]) -> dict[str, Any]:
    """The figures of one run from a cycle record's rows."""
    run = rows["phase"] == PHASE_CODES[Phase.RUN]
    started = np.flatnonzero(rows["action"] == ACTION_CODES[Action.START])
    first = int(started[0]) if started.size else len(run)
    outcome = rows["outcome"]
    hits = outcome == OUTCOME_HIT
    misses = outcome == OUTCOME_MISS
    counted = int(hits.sum() + misses.sum())
    longest = cur = 0
    for m in misses[first:]:
        cur = cur + 1 if m else 0
        longest = max(longest, cur)
    t_read = rows["t_read_ns"]
    rtt_us = (rows["t_cmd_ns"][hits] - t_read[hits]) * 1e-3
    publish_us = (rows["t_send_ns"][hits] - t_read[hits]) * 1e-3
    late = (rows["t_cmd_ns"] > 0) & ~hits & run
    robot_t = rows["robot_time_s"]
    dt_robot = np.diff(robot_t[first:])
    lost = int(np.clip(np.round(dt_robot / 1e-3) - 1, 0, None).sum()) if dt_robot.size else 0
    wall = (t_read[-1] - t_read[first]) * 1e-9 if len(t_read) > first else 0.0
    t_rel = robot_t - robot_t[0]
    e = (
        np.abs(paper_fr3_trajectory().positions(t_rel[run]) - rows["q"][run])
        if run.any()
        else np.zeros((0, 7))
    )
    ccsr = rows["control_command_success_rate"][run]
    return {
        "cycles_in_motion": int(run.sum()),
        "robot_time_s": round(float(robot_t[-1] - robot_t[first]), 3) if len(robot_t) > first else 0.0,
        "wall_time_s": round(float(wall), 3),
        "round_trip_us": summarize_us(rtt_us).as_dict(),
        "of_which_state_publish_us": summarize_us(publish_us).as_dict(),
        "success_rate": round(hits.sum() / counted, 4) if counted else None,
        "misses": int(misses.sum()),
        "late_commands_computed": int(late.sum()),
        "max_consecutive_misses": int(longest),
        "robot_cycles_lost": lost,
        "libfranka_success_rate_min": round(float(ccsr.min()), 4) if ccsr.size else None,
        "tracking_max_abs_rad": [round(float(v), 4) for v in (e.max(axis=0) if e.size else np.zeros(7))],
        "tracking_rms_rad": [
            round(float(v), 4) for v in (np.sqrt((e**2).mean(axis=0)) if e.size else np.zeros(7))
        ],
    }


def run_variant(ip: str, seconds: float, workdir: Path, extra: list[str], *, inloop: bool) -> dict[str, Any]:
    """`rabic bridge franka` for ``seconds`` of wall time in motion: with ``rabic controller``
    as a separate process over Zenoh, or (``inloop``) with ``--controller rabic``."""
    name = "inloop" if inloop else "zenoh"
    hub = f"tcp/127.0.0.1:{free_port()}"
    rec = workdir / f"{name}.npz"
    argv = ["bridge", "franka", "--robot-ip", ip, "--scene", "franky-sim", "--tau-ext", "zero",
            "--hub", hub, "--record", str(rec), *extra]  # fmt: skip
    if inloop:
        argv += ["--controller", "rabic", "--scenario", "D", "--scenario-start"]
    bridge = Child(f"bridge-{name}", rabic_argv(*argv), workdir / f"bridge-{name}.log").start()
    ctl = None
    try:
        bridge.wait_for("bridge ready", 60)
        if not inloop:
            ctl = Child(
                "controller",
                rabic_argv(
                    "controller", "--robot", "fr3", "--scenario", "D", "--scenario-start", "--hub", hub
                ),
                workdir / "controller.log",
            ).start()
        bridge.wait_for("torque control started", 60)
        time.sleep(seconds)  # the run itself
    finally:
        try:
            if ctl is not None:
                ctl.stop(20.0)  # releases the lease: the bridge damps and finishes the motion
                if bridge.alive():  # (or it did already, after a reflex: its misses reached the limit)
                    bridge.wait_for(r"safe stop \([a-z_]+\) done", 30)
        finally:  # whatever failed above: the bridge (a real-time process) never outlives the run
            bridge.stop(20.0)  # in the loop: the shutdown's safe stop damps and finishes it
    rows = dict(np.load(rec))
    out = summarize(rows)
    log = bridge.output()
    reflex = re.search(r"reflex: .*\((\w+)\)", log)  # the misses reached --miss-limit
    out["reflex"] = reflex.group(1) if reflex else None
    out["bridge_log_tail"] = log.strip().splitlines()[-1:]
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic bench bridge`."""
    parser.add_argument("--seconds", type=float, default=20.0, help="wall time per variant [s] (default 20)")
    parser.add_argument("--deadline-us", type=float, default=600.0, help="bridge deadline [µs] (default 600)")
    parser.add_argument(
        "--miss-limit", type=int, default=1000, help="misses before the safe stop (default 1000)"
    )
    parser.add_argument(
        "--sim-speed",
        type=float,
        default=1.0,
        help="franky-sim's speed, fraction of real time (default 1; see python -m franka_bridge.sim)",
    )
    parser.add_argument("--json", help="also write the figures to this file")
    parser.add_argument("--verbose", action="store_true")


def run(ns: argparse.Namespace) -> int:
    """Run both variants, each on a fresh franky-sim, and print the figures."""
    extra = ["--deadline-us", str(ns.deadline_us), "--miss-limit", str(ns.miss_limit)]
    results: dict[str, Any] = {
        "machine": {"cpus": os.cpu_count(), "loadavg_1m_start": round(os.getloadavg()[0], 2)},
        "settings": {
            "seconds": ns.seconds,
            "deadline_us": ns.deadline_us,
            "miss_limit": ns.miss_limit,
            "sim_speed": ns.sim_speed,
        },
    }
    with tempfile.TemporaryDirectory(prefix="franka-bench-") as tmp:
        workdir = Path(tmp)
        for variant in ("zenoh", "inloop"):  # each on a fresh franky-sim at θd(0)
            sim = Child(
                f"franky-sim-{variant}",
                [sys.executable, "-m", "franka_bridge.sim", "--speed", str(ns.sim_speed)],
                workdir / f"franky-sim-{variant}.log",
            ).start()
            try:
                ip = sim.wait_for(r"franky-sim ready at (\S+)", 120).group(1)
                results[variant] = run_variant(ip, ns.seconds, workdir, extra, inloop=variant == "inloop")
            finally:
                sim.stop(20.0)
    results["machine"]["loadavg_1m_end"] = round(os.getloadavg()[0], 2)
    write_json(results, ns.json)
    return 0
