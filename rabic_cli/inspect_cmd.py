"""`rabic inspect FILE.mcap [--at T | --trips]`: what happened in a recording, state by state.

Without ``--at``: the whole recording in numbers (states answered in time, late or never;
answer times; the robot's own miss count; its reflex trips with the miss run that led to
each; the longest runs; one line a minute). ``--at T``: every state and health message
from ``T − before`` to ``T + after`` seconds (read through the file's index: a second even
for a 2 GB file). ``--trips``: that table around every reflex trip. The pairing and its
caveats are :mod:`rabic_recorder.timeline`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, TextIO

from rabic_contract.errors import ParameterError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic inspect`."""
    parser.add_argument("file", help="a recording of `rabic record` / `rabic up --record` (FILE.mcap)")
    parser.add_argument(
        "--at", type=float, help="list the states around this time [s from the recording's start]"
    )
    parser.add_argument(
        "--trips", action="store_true", help="list the states around every reflex trip (reads the whole file)"
    )
    parser.add_argument(
        "--before-ms",
        type=float,
        default=30.0,
        help="how far before --at (or a trip) to list [ms] (default: 30)",
    )
    parser.add_argument("--after-ms", type=float, default=5.0, help="how far after it [ms] (default: 5)")
    parser.add_argument(
        "--bucket-s", type=float, default=60.0, help="one summary line per this many seconds (default: 60)"
    )
    parser.add_argument(
        "--deadline-us",
        type=float,
        help="a command sent later than this after its state is late [µs] (default: the paced robot's, "
        "period − 100 µs)",
    )
    parser.add_argument("--json", type=Path, help="also write everything shown to this JSON file")
    parser.add_argument("--verbose", action="store_true")


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic inspect`."""
    from rabic_recorder import timeline

    if ns.at is not None and ns.trips:
        raise ParameterError("--at/--trips", "are both given", "one of them (or neither, for the summary)")
    if ns.json is not None and not ns.json.parent.is_dir():
        raise ParameterError("--json", f"is {ns.json}", "a file in an existing directory")
    if not (ns.before_ms >= 0 and ns.after_ms >= 0):
        raise ParameterError("--before-ms/--after-ms", f"are {ns.before_ms}/{ns.after_ms}", "≥ 0 ms")
    out: dict[str, Any] = {}
    if ns.at is not None:
        span = (ns.at - ns.before_ms * 1e-3, ns.at + ns.after_ms * 1e-3)
        tl = timeline.load(ns.file, span_s=span, deadline_us=ns.deadline_us)
        rows = timeline.window(tl, ns.at, ns.before_ms, ns.after_ms)
        _header(tl, sys.stdout)
        _window(rows, ns.at, sys.stdout)
        out = {"at_s": ns.at, "rows": rows}
    else:
        tl = timeline.load(ns.file, deadline_us=ns.deadline_us)
        summary = timeline.summarise(tl, bucket_s=ns.bucket_s)
        out = {"summary": summary}
        _header(tl, sys.stdout)
        if ns.trips:
            out["trips"] = []
            for trip in summary["trips"]:
                rows = timeline.window(tl, trip["t_s"], ns.before_ms, ns.after_ms)
                print(f"\nreflex at {trip['t_s']:.4f} s (tick {trip['tick']}): {trip['reason'] or '?'}")
                _window(rows, trip["t_s"], sys.stdout)
                out["trips"].append({"trip": trip, "rows": rows})
            if not summary["trips"]:
                print("no reflex trip in the recording")
        else:
            _summary(summary, sys.stdout)
    if ns.json is not None:
        ns.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


def _n(x: int) -> str:
    return f"{x:,}".replace(",", " ")


def _header(tl: Any, fh: TextIO) -> None:
    state = "complete" if tl.complete else f"truncated ({tl.error})"
    print(
        f"{tl.path.name} ({state}): robot {tl.robot_id or '?'} ({tl.model or '?'}, {tl.dof} joints, "
        f"period {tl.period_ns / 1e3:.0f} µs); a command sent more than {tl.deadline_ns / 1e3:.0f} µs "
        "after its state is late",
        file=fh,
    )
    if tl.clock_warning:
        print(f"warning: {tl.clock_warning}", file=fh)


def _summary(s: dict[str, Any], fh: TextIO) -> None:
    awaited = s["in_time"] + s["late"] + s["unanswered"]
    pct = 100.0 / max(1, awaited)
    a = s["answer_us"]
    robot = s["robot_reported"]
    ours = s["missed_by_the_controller_in_the_reported_span"]
    rejected = ", ".join(f"{k} {v}" for k, v in s["rejected"].items()) or "none"
    lines = [
        f"{s['span_s'][0]:.3f}–{s['span_s'][1]:.3f} s: {_n(s['states'])} states ({_n(awaited)} awaited an "
        f"answer, {_n(s['not_awaited'])} idle or stopped), {_n(s['commands'])} commands from "
        f"{', '.join(s['controllers']) or 'no controller'}; rejected payloads: {rejected}",
        f"answered in time {s['in_time'] * pct:.3f} %, late {_n(s['late'])} ({s['late'] * pct:.3f} %), "
        f"never {_n(s['unanswered'])} ({s['unanswered'] * pct:.3f} %); answer time p50 {a['p50']:.0f}, "
        f"p99 {a['p99']:.0f}, max {a['max']:.0f} µs",
        f"the robot reported {_n(robot['misses'])} misses in {_n(robot['cycles'])} cycles, longest run "
        f"{robot['longest_run']}, success rate down to {robot['success_rate_min']:.2f}; of them the "
        f"controller answered {_n(ours)} late or never, and {_n(max(0, robot['misses'] - ours))} were "
        "sent in time and reached the robot after its deadline (the way back, or a slow robot)",
        robot_missed_line(s["robot_missed"]),
        f"the robot's longest gap between two states: {s['max_state_gap_us']:.0f} µs, at "
        f"{s['max_state_gap_t_s']:.4f} s; restarts: {s['robot_restarts']}",
    ]
    lines.append(f"reflex trips: {len(s['trips'])}")
    for t in s["trips"]:
        b = t["before"]
        lines.append(
            f"  {t['t_s']:10.4f} s  tick {t['tick']}  {t['reason'] or '?'}: of the "
            f"{b['late'] + b['unanswered'] + b['in_time']} states before it the controller answered "
            f"{b['late']} late, {b['unanswered']} never and {b['in_time']} in time (arriving too late); "
            f"the latest answer {b['worst_answer_us']:.0f} µs"
        )
    lines.append("longest miss runs (late or never answered, in a row):")
    for r in s["longest_runs"]:
        lines.append(
            f"  {r['t_s']:10.4f} s  tick {r['tick']}  {r['length']} ({r['late']} late, "
            f"{r['unanswered']} never; the latest answer {r['worst_answer_us']:.0f} µs)"
        )
    lines.append(
        f"{'t [s]':>8} {'states':>7} {'late':>6} {'never':>6} {'run':>4} {'answer p50/p99/max [µs]':>24} "
        f"{'state gap':>10}   robot: {'misses':>6} {'run':>4} {'sr min':>6}"
    )
    for b in s["buckets"]:
        ans, rb = b["answer_us"], b["robot"]
        lines.append(
            f"{b['t_s']:8.0f} {b['states']:7d} {b['late']:6d} {b['unanswered']:6d} {b['longest_run']:4d} "
            f"{ans['p50']:8.0f}/{ans['p99']:.0f}/{ans['max']:<8.0f} {b['max_state_gap_us']:10.0f}   "
            f"       {rb['misses']:6d} {rb['longest_run']:4d} {rb['success_rate_min']:6.2f}"
        )
    print("\n".join(lines), file=fh)


def robot_missed_line(m: dict[str, Any]) -> str:
    """The states the robot missed, read from its success rate, by cause."""
    a, h = m["answer_us_in_time_missed"], m["answer_us_hit"]
    return (
        f"state by state, from the robot's success rate ({_n(m['known'])} states known): it missed "
        f"{_n(m['missed'])}, answered late {_n(m['answered_late'])}, never {_n(m['never_answered'])}, in "
        f"time {_n(m['answered_in_time'])}; those in time left the controller p50 {a['p50']:.0f} / p99 "
        f"{a['p99']:.0f} µs after their state (the states it did not miss: {h['p50']:.0f} / {h['p99']:.0f}), "
        f"and after {_n(m['in_time_then_robot_late'])} of them the robot's next state came late too"
    )


def _window(rows: list[dict[str, Any]], at_s: float, fh: TextIO) -> None:
    print(
        f"{'t − at [ms]':>11} {'tick':>9} {'gap [µs]':>9} {'answer [µs]':>11}  {'status':<12} {'mode':<7} sr"
        "    robot",
        file=fh,
    )
    for r in rows:
        dt_ms = (r["t_s"] - at_s) * 1e3
        if r["kind"] == "state":
            gap = "" if r["gap_us"] is None else f"{r['gap_us']:.0f}"
            ans = "" if r["answer_us"] is None else f"{r['answer_us']:.0f}"
            more = f" ×{r['answers']}" if r["answers"] > 1 else ""
            print(
                f"{dt_ms:11.3f} {r['tick']:9d} {gap:>9} {ans:>11}{more}  {r['status']:<12} {r['mode']:<7} "
                f"{r['success_rate']:.2f}  {r['robot'] or ''}",
                file=fh,
            )
        else:
            reflex = f", reflex: {r['reflex_reason'] or 'on'}" if r["reflex"] else ""
            print(
                f"{dt_ms:11.3f}  health: {r['misses']} misses so far, run now {r['consecutive_misses']}, "
                f"longest since the last {r['run_recent']}, "
                f"success rate ≥ {r['success_rate_low']:.2f}{reflex}",
                file=fh,
            )
    if not rows:
        print("(nothing recorded in that window)", file=fh)
