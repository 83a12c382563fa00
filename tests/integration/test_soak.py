# mypy: disallow-untyped-calls=False
"""`rabic bench soak` for 2 minutes with a recording: the long-run benchmark's plumbing and
generous bounds that catch breakage (the figures themselves are the benchmark's).

- Deadlines kept: under 2 % of the cycles missed (the benchmark's goal, no reflex at all,
  is measured by the long run: on this VM an occasional 20 ms stall still trips one).
- Memory bounded: after a warm-up minute (imports, first calls, Zenoh's buffers, the
  recorder's first chunks), no process grows by more than ``RSS_GROWTH_MB`` in the
  second minute. A leak of one small object per 1 kHz tick (~100 B) already gives ~6 MB
  a minute; the issue's goal for the long run is 5 MB over 30 minutes.
- The recording is complete: the file ends with its summary and footer, reads back with
  :func:`~rabic_recorder.recorder.read_recording` (what `rabic replay` reads), and holds at
  least 99.9 % of the states the robot numbered over the recorded span (its ``seq`` goes
  up by one per state), every one also on the JSON channel.
- Rows: one per minute, each with the robot driven nearly all of it, and the controller's
  estimates present and finite.
- The kernel's DAMON reclaim, where it runs and the test has root, is paused while the
  loops run (their real-time scope: :mod:`rabic_contract.reclaim`): its kdamond's CPU
  stays under ``KDAMOND_PAUSED_PERCENT`` in every row (running, it took 0.7-0.95 % of a
  core in 4-minute soaks with the dashboard and the recorder; paused, 0.003 %).

The dashboard is left out: a headless chromium rendering WebGL in software wants ~1.5
cores of this 2-core budget, and the browser suite already covers the page.
The loop runs in real time (``--rt``; ``test_recording.py`` says why a recording needs
it on a loaded machine: without it a sender's transmit thread can wait long enough for
Zenoh to drop samples at the sender, for every subscriber).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path

import pytest

from rabic_contract.reclaim import running_contexts
from rabic_recorder.recorder import ReadResult, read_recording
from tests.integration.conftest import Proc

pytestmark = [pytest.mark.integration, pytest.mark.slow]

MINUTES = 2
ROW_S = 30.0
WARMUP_S = 30.0
"""Rows of 30 s after a 30 s warm-up: the RSS floors' growth needs two rows that start after
it (a row's floor covers the whole row)."""
RSS_GROWTH_MB = 30.0
RECORDED_MIN_FRACTION = 0.999
DRIVEN_MIN_FRACTION = 0.9
STALL_S = 2.0
"""The machine-stall brackets before and after the run, short here (the benchmark: 20 s)."""
"""Cycles counted in a row ≥ this × its 1 kHz ticks (start-up is before the first row)."""
KDAMOND_PAUSED_PERCENT = 0.2


def test_two_minute_soak_with_recording(spawn: Callable[..., Proc], tmp_path: Path) -> None:
    out, mcap, png = tmp_path / "soak.json", tmp_path / "soak.mcap", tmp_path / "soak.png"
    soak = spawn(
        "soak",
        "bench",
        "soak",
        "--minutes",
        str(MINUTES),
        "--record",
        str(mcap),
        "--json",
        str(out),
        "--png",
        str(png),
        "--logs",
        str(tmp_path / "logs"),
        "--rt",
        "--stall-seconds",
        str(STALL_S),
        "--row-seconds",
        str(ROW_S),
        "--warmup-seconds",
        str(WARMUP_S),
    )
    code = soak.wait(MINUTES * 60 + 300)
    assert code == 0, soak.output()[-4000:]
    result = json.loads(out.read_text())
    assert result["completed"], result["error"]
    rows, summary = result["rows"], result["summary"]

    assert len(rows) == round(MINUTES * 60 / ROW_S), [r["t_end_s"] for r in rows]
    for r in rows:
        assert r["cycles"] >= DRIVEN_MIN_FRACTION * 1000 * r["seconds"], r
        assert r["telemetry_messages"] > 0 and r["phi_abs_max"] is not None, r
        assert all(math.isfinite(x) for x in r["phi_abs_max"] + r["psi_max"]), r
        assert set(r["rss_MB"]) == {"emulator", "controller", "recorder", "bench"}, r["rss_MB"]
        for k, mb in r["rss_MB"].items():  # read ~160 times a row: the end reading lies within
            assert r["rss_floor_MB"][k] <= mb <= r["rss_peak_MB"][k], (k, r)
        if os.geteuid() == 0 and running_contexts():
            assert r["kernel_cpu_percent"]["kdamond"] < KDAMOND_PAUSED_PERCENT, r["kernel_cpu_percent"]

    # The benchmark's goal is no reflex at all; on this 2-core VM with other work a 20 ms
    # stall still happens now and then (the note of issue 14 has the figures), so the test
    # bounds what a broken loop would exceed by far: the misses.
    cycles = sum(r["cycles"] for r in rows)
    misses = sum(r["misses"] for r in rows)
    assert misses < 0.02 * cycles, (misses, cycles, summary["reflex_trips"], soak.output()[-4000:])

    for growth in (summary["rss_growth_MB"], summary["rss_floor_growth_MB"]):
        assert set(growth) == {"emulator", "controller", "recorder", "bench"}, growth
        assert all(g is not None and g < RSS_GROWTH_MB for g in growth.values()), growth

    # the recording, read here directly rather than through the soak's own check
    res = ReadResult()
    seqs: list[int] = []
    first_command: int | None = None
    json_states = 0
    for msg in read_recording(mcap, res):
        if msg.kind == "state":
            if msg.raw:
                seqs.append(msg.sequence)
            else:
                json_states += 1
        elif msg.kind == "command" and msg.raw and first_command is None:
            first_command = msg.sequence
    assert res.complete, res.error
    # the recorder was subscribed before the controller started: its first command (seq 0) is in
    assert first_command == 0, first_command
    assert seqs == sorted(seqs), "states out of order in the file"
    published = seqs[-1] - seqs[0] + 1
    assert published > 0.9 * MINUTES * 60_000, published  # it recorded the whole run
    assert len(seqs) >= RECORDED_MIN_FRACTION * published, (len(seqs), published)
    assert json_states == len(seqs)
    assert result["recording"]["kinds"]["state"]["recorded"] == len(seqs)
    # who missed, read from the recording: a state the controller answered late or never is
    # one the robot missed (a command sent after the deadline arrives after it), so its count
    # is within the robot's own (±2: the edges of the robot's health-reported span)
    who = result["recording"]["misses"]
    assert who["controller_late_or_never_in_the_robots_span"] <= who["robot_counted"] + 2, who
    assert who["robot_counted"] >= 0.5 * misses, (who, misses)  # the same run, as the robot saw it
    # state by state, from the robot's success rate: the robot's own misses, its count within
    # a few (the states at the edges of its health-reported span, or not known there)
    per = who["per_state"]
    assert abs(per["missed"] - who["robot_counted"]) <= max(5, 0.05 * who["robot_counted"]), who
    assert per["answered_late"] + per["never_answered"] + per["answered_in_time"] == per["missed"], per
    # the recording also holds the start-up and the stop, outside the rows
    assert len(who["trips"]) >= summary["reflex_trips"], (who["trips"], summary["reflex_trips"])

    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # the machine's own stalls, before and after, on every CPU the run may use
    stalls = summary["machine_stalls"]
    assert set(stalls) == {"before", "after"}, stalls
    for m in stalls.values():
        assert m["rt"] is True and m["cpus"], m
        for cpu in m["cpus"].values():
            assert STALL_S * 0.7 <= cpu["spun_s"] <= STALL_S * 1.5, m
            assert 0.0 <= cpu["lost_fraction"] < 0.5, m
        assert 0.0 <= m["stalled_period_rate"] <= 1.0, m
    assert "machine stalls ≥ 500 µs" in soak.output()

    # the observers above the loop watched the whole run; each trip is told apart
    seen = summary["observed_stalls"]
    assert seen["rt"] is True, seen
    assert MINUTES * 60 * 0.95 <= seen["observed_s"] <= MINUTES * 60 + 30, seen
    assert seen["trips"] >= summary["reflex_trips"] and len(seen["trip_detail"]) == seen["trips"], seen
    # trips while the soak stopped its processes are counted apart (and fail the no-reflex goal)
    assert 0 <= summary["reflex_trips_at_stop"] <= seen["trips"] - summary["reflex_trips"], summary
    no_trip = summary["reflex_trips"] == 0 and summary["reflex_trips_at_stop"] == 0
    assert result["goals"]["no_reflex"] == no_trip, result["goals"]
    assert set(seen["ge_ms_per_cpu"]) == {"1", "10"}, seen
    for r in rows:
        assert set(r["observed_stalls_ge_ms"]) == {"1", "10"}, r
    long_in_rows = sum(r["observed_stalls_ge_ms"]["1"] for r in rows)
    assert long_in_rows <= sum(seen["ge_ms_per_cpu"]["1"].values()), (long_in_rows, seen)
    assert "observed stalls over" in soak.output()
