"""`rabic bench soak --minutes M [--dashboard] [--record FILE] [--model fr3|wmm] [--json FILE]`:
the closed loop for a long time, one row of figures per minute.

The emulator and the controller run as separate processes in real time (as in `rabic
bench loop`), the scenario's trajectory running on: the FR3's scenario D sweep is
periodic; on the WMM (scenario B.3, 6.5 s) the soak restarts the scenario each period
through the robot's control key (``restart_scenario``), as a user would. With ``--record``
`rabic record` writes every message to an MCAP file (started after the robot and subscribed
before the controller starts, as `rabic up --record` does); with ``--dashboard`` `rabic
dashboard` runs with a headless chromium on its page, both pinned to one CPU and niced as
in `rabic bench loop --dashboard` (:mod:`rabic_cli.bench.dashboard`).

Every row (``--row-seconds``, default 60): cycles, misses, longest miss run, lowest
success rate, reflex trips, round trip p50/p99/max (:class:`~.soak_watch.HealthTally`
says how they are composed from the robot's 10 Hz health), CPU and RSS of every process
(the browser with all its processes, ``bench`` is this process), the largest |φ̂| and ψ̂
per joint, and the recording's recorded / published counts per kind (published: the
senders' ``seq`` span over what was recorded). At the end (or on Ctrl-C): the summary
with the issue's goals, a PNG of the series and the JSON; the recording is read back
whole with :func:`rabic_recorder.recorder.read_recording` (what `rabic replay` reads).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import zenoh

from dashboard.headless import END_DEAD_LINE, END_LIVE_LINE, last_page_memory, plots_at_end
from rabic_cli.bench.results import LoopBenchConfig, loop_children, write_json
from rabic_cli.bench.soak_report import goals, row_line, summarize, summary_lines, write_figure
from rabic_cli.bench.soak_watch import (
    MEMORY_SAMPLE_S,
    EstimatePeaks,
    HealthTally,
    ProcessSampler,
    RecordingTail,
    SeqCount,
)
from rabic_cli.bench.stalls import Observed, Observers, measure_stalls, stalls_at_trip
from rabic_cli.common import wait_recorder
from rabic_contract.client import control_request
from rabic_contract.errors import ParameterError
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import REFLEX_COMMUNICATION, VERB_RECOVER, VERB_RESTART_SCENARIO, HealthMsg
from rabic_contract.proc import Child, ChildError, free_port, rabic_argv, stop_all
from rabic_contract.reclaim import kdamond_pids
from rabic_contract.rt import add_rt_switch
from rabic_contract.zenoh_config import ZenohOptions, open_session

TAIL_PERIOD_S = 2.0
"""How often the recording is followed (small reads: no burst of CPU next to the loop)."""
START_TIMEOUT_S = 60.0
"""Wait this long for the loop to be driven, the recorder and the dashboard to be ready."""
PAGE_TIMEOUT_S = 120.0
"""And for the browser's page to show the robot and the controller live."""
RECORDER_STOP_TIMEOUT_S = 120.0
"""The recorder's SIGTERM → SIGKILL grace: a killed recorder leaves a file without summary."""
RECORDING_LOG = "recording robot"
"""What `rabic record` logs once it is subscribed."""


@dataclass(frozen=True, slots=True)
class SoakConfig:
    """What `rabic bench soak` was asked to run.

    Attributes:
        minutes: how long [min] (a float: tests run a fraction).
        model: ``fr3`` (scenario D) or ``wmm`` (scenario B.3, restarted each period).
        dashboard: also run the dashboard with a headless chromium on its page.
        record: also record every message to this MCAP file.
        json_path: write the rows and the summary here.
        png_path: the figure (default: next to ``json_path``, else ``soak-{model}.png``).
        row_s: seconds per row [s].
        warmup_s: RSS growth is measured from the first row ending after this [s].
        rt: real-time scheduling for the emulator and the controller, each on its own CPU
            (as `rabic up`, the default; False: ``--no-rt`` for both).
        idle_poll: with ``rt``, the loops' pinned CPUs poll instead of halting where they
            cannot be told to (``--no-idle-poll``: False).
        logs: keep the processes' logs in this directory (default: next to the figure,
            ``{figure stem}-logs``: a long run's anomaly needs its logs afterwards).
        stall_s: measure the machine's own stalls (:mod:`rabic_cli.bench.stalls`) this long
            before the run and again after it [s]; 0: not at all. Over half an hour the
            machine changes: the two brackets show by how much.
        observe_stalls: watch every CPU through the run with observers above the loop
            (:class:`~rabic_cli.bench.stalls.Observers`, ~2 % of each CPU), so that each
            reflex trip is told apart as the machine's (a CPU stalled ≥ 10 ms around it) or
            the software's, and each row counts the machine's long stalls.
    """

    minutes: float
    model: str = "fr3"
    dashboard: bool = False
    record: Path | None = None
    json_path: str | None = None
    png_path: Path | None = None
    row_s: float = 60.0
    warmup_s: float = 60.0
    rt: bool = True
    idle_poll: bool = True
    logs: Path | None = None
    stall_s: float = 20.0
    observe_stalls: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.minutes) and self.minutes > 0):
            raise ParameterError("minutes", f"is {self.minutes}", "a duration > 0 [min]")
        if self.model not in ("fr3", "wmm"):
            raise ParameterError("model", f"is {self.model!r}", "fr3 or wmm")
        if not 1.0 <= self.row_s <= 3600.0:
            raise ParameterError("row-seconds", f"is {self.row_s}", "1 to 3600 [s]")
        if not (math.isfinite(self.stall_s) and 0.0 <= self.stall_s <= 600.0):
            raise ParameterError("stall-seconds", f"is {self.stall_s}", "0 (none) to 600 [s]")

    @property
    def screenshot_path(self) -> Path:
        """Where the page's screenshot at the end goes (with ``--dashboard``)."""
        f = self.figure_path
        return f.with_name(f.stem + "-page.png")

    @property
    def logs_path(self) -> Path:
        """Where the processes' logs are kept."""
        if self.logs is not None:
            return self.logs
        f = self.figure_path
        return f.with_name(f.stem + "-logs")

    @property
    def figure_path(self) -> Path:
        """Where the PNG goes."""
        if self.png_path is not None:
            return self.png_path
        if self.json_path:
            return Path(self.json_path).with_suffix(".png")
        return Path(f"soak-{self.model}.png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic bench soak`."""
    parser.add_argument("--minutes", type=float, required=True, help="how long [min] (e.g. 30, or 2)")
    parser.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    parser.add_argument("--dashboard", action="store_true", help="also the dashboard + a headless chromium")
    parser.add_argument("--record", help="also record every message to this MCAP file")
    parser.add_argument("--json", help="write the rows and the summary to this file")
    parser.add_argument("--png", help="the figure (default: next to --json, else soak-MODEL.png)")
    parser.add_argument("--row-seconds", type=float, default=60.0, help="seconds per row (default: 60)")
    parser.add_argument("--warmup-seconds", type=float, default=60.0, help="RSS growth counts after this")
    add_rt_switch(parser, "real time for emulator and controller, each on its own CPU")
    parser.add_argument(
        "--logs",
        help="keep the processes' logs in this directory (default: next to the figure, FIGURE-logs/)",
    )
    parser.add_argument(
        "--stall-seconds",
        type=float,
        default=20.0,
        help="measure the machine's own stalls this long before and after the run (0: not; default 20)",
    )
    parser.add_argument(
        "--no-observe-stalls",
        dest="observe_stalls",
        action="store_false",
        help="no stall observers during the run (default: one per CPU above the loop, ~2 %% of it, "
        "to tell each reflex trip apart as the machine's or the software's)",
    )
    parser.add_argument("--verbose", action="store_true")


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic bench soak`."""
    cfg = SoakConfig(
        minutes=ns.minutes,
        model=ns.model,
        dashboard=ns.dashboard,
        record=Path(ns.record) if ns.record else None,
        json_path=ns.json,
        png_path=Path(ns.png) if ns.png else None,
        row_s=ns.row_seconds,
        warmup_s=ns.warmup_seconds,
        rt=ns.rt,
        idle_poll=ns.idle_poll,
        logs=Path(ns.logs) if ns.logs else None,
        stall_s=ns.stall_seconds,
        observe_stalls=ns.observe_stalls,
    )
    logs = cfg.logs_path
    logs.mkdir(parents=True, exist_ok=True)
    result = soak(cfg, logs)
    return 0 if result["completed"] else 1


def _check_alive(children: list[Child]) -> None:
    for c in children:
        if not c.alive():
            raise ChildError(f"{c.name} exited ({c.returncode}):\n{c.output()[-2000:]}")


class _Recovery:
    """Sends ``recover`` when the robot is in a communication reflex, as a user of a real
    FR3 does (the soak runs on; every trip is counted in its row), at most once a second."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.session = session
        self.robot = robot
        self.sent = 0
        self._last_ns = 0

    def __call__(self, h: HealthMsg | None) -> bool:
        """Whether ``h`` shows a reflex (a recover was sent, unless one just was)."""
        if h is None or not h.reflex:
            return False
        now = time.monotonic_ns()
        if h.reflex_reason == REFLEX_COMMUNICATION and now - self._last_ns > 1_000_000_000:
            control_request(self.session, self.robot, "soak", VERB_RECOVER, timeout_s=1.0)
            self.sent += 1
            self._last_ns = now
        return True


def _wait_driven(tally: HealthTally, children: list[Child], recovery: _Recovery, timeout_s: float) -> None:
    """Until the controller drives the robot, out of any reflex (the start-up, imports and
    first calls, or the page's shader compilation, can trip one on a loaded machine)."""
    deadline = time.monotonic() + timeout_s
    while True:
        h = tally.last
        if h is not None and h.lease_holder and h.cycles > 0 and not recovery(h):
            return
        _check_alive(children)
        if time.monotonic() > deadline:
            raise ChildError(f"the controller did not drive the robot within {timeout_s:.0f} s")
        time.sleep(0.1)


def _stop_children(children: list[Child]) -> None:
    """The page and the dashboard first, then the recorder while the loop still runs (its
    file ends with the loop live; it may take a while to write what it has queued and the
    summary on a loaded machine), then the loop."""
    ui = [c for c in children if c.name in ("dashboard", "browser")]
    recorder = [c for c in children if c.name == "recorder"]
    stop_all(ui, timeout_s=150)  # the browser checks the page and takes its screenshot first
    stop_all(recorder, timeout_s=RECORDER_STOP_TIMEOUT_S)
    stop_all([c for c in children if c not in ui and c not in recorder], timeout_s=15)


def _start_dashboard(
    model: str, hub: str, workdir: Path, screenshot: Path, memory_every_s: float
) -> list[Child]:
    """`rabic dashboard` and a headless chromium on its page, pinned and niced; returns
    both once the page shows the robot and the controller live. The browser prints the
    page's memory every ``memory_every_s``; when stopped, it says whether the page is still
    live and saves it to ``screenshot``."""
    from dashboard.headless import READY_LINE, require_chromium
    from rabic_cli.bench.dashboard import LISTENING, pinned, ui_cpus

    require_chromium()
    ui = ui_cpus(os.sched_getaffinity(0))
    dash = Child(
        "dashboard",
        pinned(ui, rabic_argv("dashboard", "--robot", model, "--port", "0", "--hub", hub)),
        workdir / "dashboard.log",
    ).start()
    m = dash.wait_for(LISTENING, START_TIMEOUT_S)
    url = f"http://{m.group(1)}:{m.group(2)}/"
    browser = Child(
        "browser",
        pinned(
            ui,
            [
                *(sys.executable, "-m", "dashboard.headless", url),
                *("--screenshot", str(screenshot), "--memory-every", f"{memory_every_s:g}"),
            ],
        ),
        workdir / "browser.log",
    )
    browser.start()
    try:
        browser.wait_for(READY_LINE, PAGE_TIMEOUT_S)
    except ChildError:
        stop_all([dash, browser])
        raise
    return [dash, browser]


def check_recording(path: Path) -> dict[str, Any]:
    """Read the whole recording back as `rabic replay` does: whether it is complete, and
    per kind the raw messages recorded against those published over the recorded span;
    plus the recorder's own summary (its ``seq`` gap counts)."""
    from mcap.reader import make_reader

    from rabic_recorder.recorder import STREAMS, ReadResult, read_recording

    res = ReadResult()
    kinds = {k: SeqCount() for k in STREAMS}
    for msg in read_recording(path, res, raw=True):
        if msg.kind in kinds:
            kinds[msg.kind].add(msg.sequence)
    recorder_summary: dict[str, Any] = {}
    with contextlib.suppress(Exception), open(path, "rb") as fh:
        for md in make_reader(fh).iter_metadata():
            if md.name == "rabic.recording":
                recorder_summary = {k: json.loads(v) for k, v in md.metadata.items()}
    return {
        "path": str(path),
        "complete": res.complete,
        "error": res.error,
        "MB": round(path.stat().st_size / 1e6, 1),
        "kinds": {k: c.as_dict() for k, c in kinds.items()},
        "recorder_summary": recorder_summary,
        "misses": misses_from_recording(path),
    }


def misses_from_recording(path: Path) -> dict[str, Any]:
    """Who missed, from the recording (`rabic inspect`'s pairing): the robot's own count,
    how many of those states the controller answered late or never, the robot's misses state
    by state (``per_state``: :func:`rabic_recorder.timeline.robot_missed`), and each trip
    with the 20 states before it. ~2.5 min and ~0.6 GB for a 30-minute recording."""
    from rabic_recorder import timeline

    s = timeline.summarise(timeline.load(path))
    robot = s["robot_reported"]
    ours = s["missed_by_the_controller_in_the_reported_span"]
    return {
        "robot_counted": robot["misses"],
        "controller_late": s["late"],
        "controller_never": s["unanswered"],
        "controller_late_or_never_in_the_robots_span": ours,
        "sent_in_time_arrived_late": max(0, robot["misses"] - ours),
        "per_state": s["robot_missed"],
        "answer_us": s["answer_us"],
        "max_state_gap_us": s["max_state_gap_us"],
        "max_state_gap_t_s": s["max_state_gap_t_s"],
        "trips": s["trips"],
    }


class _Stop:
    """SIGINT/SIGTERM end the soak early (with the summary)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Stop:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._on_signal)
        return self

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        del frame
        self.signal = signum
        self.event.set()

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def _row(
    index: int,
    t0_ns: int,
    now_ns: int,
    row_start_ns: int,
    tally: HealthTally,
    peaks: EstimatePeaks,
    sampler: ProcessSampler,
    tail: RecordingTail | None,
    browser: Child | None,
) -> dict[str, Any]:
    row: dict[str, Any] = {
        "index": index,
        "t_end_s": round((now_ns - t0_ns) * 1e-9, 2),
        "seconds": round((now_ns - row_start_ns) * 1e-9, 2),
        **tally.take_row(),
        **peaks.take_row(),
        **sampler.take_row(now_ns),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    if tail is not None:
        tail.poll()
        row["recording"] = tail.counts()
    if browser is not None:
        row["page_memory"] = last_page_memory(browser.output())
    return row


OBSERVED_LONG_NS = (1_000_000, 10_000_000)
"""Each row counts the observed stalls of at least these lengths [ns] (any CPU)."""


def add_observed_stalls(rows: list[dict[str, Any]], t0_ns: int, seen: Observed) -> None:
    """Add to each row the observed stalls of at least each of :data:`OBSERVED_LONG_NS`
    that started in it (``observed_stalls_ge_ms``: ``{"1": n, "10": n}``, any CPU)."""
    for row in rows:
        a = t0_ns + int((row["t_end_s"] - row["seconds"]) * 1e9)
        b = t0_ns + int(row["t_end_s"] * 1e9)
        inside = [length for _, start, length in seen.stalls_between(a, b) if a <= start < b]
        row["observed_stalls_ge_ms"] = {
            f"{n // 1_000_000}": sum(1 for x in inside if x >= n) for n in OBSERVED_LONG_NS
        }


def observed_summary(seen: Observed, trips: list[tuple[int, int, int]], t0_ns: int) -> dict[str, Any]:
    """What the observers saw over the run, and which reflex trips a machine stall explains
    (:func:`~rabic_cli.bench.stalls.stalls_at_trip`)."""
    detail = []
    for before, trip, tick in trips:
        found = stalls_at_trip(seen, before, trip)
        detail.append(
            {
                "t_s": round((trip - t0_ns) * 1e-9, 2),
                "tick": tick,
                "stalls": [[cpu, round(length / 1e6, 2)] for cpu, _, length in found],
            }
        )
    a, b = seen.span_ns
    return {
        "rt": seen.rt,
        "observed_s": round((b - a) * 1e-9, 1),
        "ge_ms_per_cpu": {
            f"{n // 1_000_000}": {
                str(cpu): sum(1 for _, lateness in gaps if lateness >= n)
                for cpu, gaps in sorted(seen.late_by_cpu.items())
            }
            for n in OBSERVED_LONG_NS
        },
        "max_ms_per_cpu": {
            str(cpu): round(max((x for _, x in gaps), default=0) / 1e6, 2)
            for cpu, gaps in sorted(seen.late_by_cpu.items())
        },
        "trips": len(trips),
        "trips_during_machine_stall": sum(1 for d in detail if d["stalls"]),
        "trip_detail": detail,
    }


def soak(cfg: SoakConfig, workdir: Path) -> dict[str, Any]:
    """Run the soak; print a line per row and the summary; write the PNG and the JSON.

    Returns the JSON document (``completed``: it ran the full time).
    """
    from rabic_scenarios.catalog import scenario_for

    scenario = scenario_for(cfg.model, None)
    restart_s = scenario.duration_s if cfg.model == "wmm" else None
    hub = f"tcp/127.0.0.1:{free_port()}"
    keys = RobotKeys.for_robot(cfg.model)
    tally, peaks, sampler = HealthTally(), EstimatePeaks(), ProcessSampler()
    children = loop_children(
        LoopBenchConfig(model=cfg.model, rt=cfg.rt, idle_poll=cfg.idle_poll), hub, None, workdir
    )
    tail = RecordingTail(cfg.record) if cfg.record is not None else None
    rows: list[dict[str, Any]] = []
    n_rows = math.ceil(cfg.minutes * 60.0 / cfg.row_s - 1e-9)
    error = ""
    restarts_sent = 0
    recoveries_at_start = 0
    stopped_by: int | None = None
    stalls: dict[str, Any] = {}
    observers: Observers | None = None
    seen: Observed | None = None
    t0 = 0
    rows_end: int | None = None
    browser: Child | None = None
    if cfg.stall_s > 0:
        print(f"soak: the machine's own stalls, {cfg.stall_s:g} s ...", flush=True)
        stalls["before"] = measure_stalls(cfg.stall_s, rt=cfg.rt)
    with _Stop() as stop, open_session(ZenohOptions(hub_endpoint=hub)) as session:
        subs = [
            session.declare_subscriber(keys.health, lambda s: tally.on_payload(s.payload.to_bytes())),
            session.declare_subscriber(keys.telemetry, lambda s: peaks.on_payload(s.payload.to_bytes())),
        ]
        recovery = _Recovery(session, cfg.model)
        try:
            # as `rabic up --record` starts them: the robot, the recorder (subscribed), then the
            # controller, so the recording holds the controller's whole run (a recorder that
            # joined the running loop lost 5 commands in its first 5 ms: soak k, 2026-12-24)
            for c in list(children):
                c.start()
                if c.name == "emulator" and cfg.record is not None:
                    cfg.record.parent.mkdir(parents=True, exist_ok=True)
                    rec = Child(
                        "recorder",
                        rabic_argv("record", "--robot", cfg.model, "--out", str(cfg.record), "--hub", hub),
                        workdir / "recorder.log",
                    )
                    children.append(rec.start())  # (stopped with the others, whatever happens next)
                    rec.wait_for(RECORDING_LOG, START_TIMEOUT_S)
                    wait_recorder(session, cfg.model, rec)
            _wait_driven(tally, children, recovery, START_TIMEOUT_S)
            if cfg.dashboard:
                children += _start_dashboard(
                    cfg.model, hub, workdir, cfg.screenshot_path, memory_every_s=min(cfg.row_s, 60.0) / 2
                )
                browser = children[-1]
            _wait_driven(tally, children, recovery, START_TIMEOUT_S)  # after the page's load
            recoveries_at_start = recovery.sent
            for c in children:  # the browser with its processes; the loops without their idle pollers
                sampler.watch(c.name, c.pid, tree=c.name == "browser")
            sampler.watch("bench", os.getpid(), tree=False)
            for i, pid in enumerate(kdamond_pids()):  # the kernel's DAMON: paused while the loops run
                sampler.watch_kernel_thread("kdamond" if i == 0 else f"kdamond{i}", pid)
            print(
                f"soak: {cfg.model} scenario {scenario.name}, {cfg.minutes:g} min, rows of {cfg.row_s:g} s, "
                f"{', '.join(c.name for c in children)}; logs in {workdir}",
                flush=True,
            )
            if cfg.observe_stalls:  # ended at the loop's end, before anything is stopped
                observers = Observers(cfg.minutes * 60.0 + 600.0)
            t0 = time.monotonic_ns()
            end_ns = t0 + int(cfg.minutes * 60e9)
            row_start = t0
            tally.take_row()  # rows count from t0
            peaks.take_row()
            sampler.start(t0)
            next_row = t0 + int(cfg.row_s * 1e9)
            next_tail = t0 + int(TAIL_PERIOD_S * 1e9)
            next_memory = t0 + int(MEMORY_SAMPLE_S * 1e9)
            next_restart = None if restart_s is None else t0 + int(restart_s * 1e9)
            while not stop.event.is_set():
                now = time.monotonic_ns()
                if next_restart is not None and now >= next_restart:
                    control_request(session, cfg.model, "soak", VERB_RESTART_SCENARIO, timeout_s=1.0)
                    restarts_sent += 1
                    next_restart += int(restart_s * 1e9) if restart_s else 0
                recovery(tally.last)
                if tail is not None and now >= next_tail:
                    tail.poll()
                    next_tail = now + int(TAIL_PERIOD_S * 1e9)
                if now >= next_memory:
                    sampler.sample_memory()
                    next_memory = now + int(MEMORY_SAMPLE_S * 1e9)
                if now >= min(next_row, end_ns):
                    rows.append(_row(len(rows), t0, now, row_start, tally, peaks, sampler, tail, browser))
                    print(row_line(rows[-1], n_rows), flush=True)
                    row_start, next_row = now, next_row + int(cfg.row_s * 1e9)
                    rows_end = now
                    if now >= end_ns:
                        break
                _check_alive(children)
                wake = min(
                    next_row, end_ns, next_memory, next_tail if tail else end_ns, next_restart or end_ns
                )
                stop.event.wait(max(0.0, min(0.5, (wake - time.monotonic_ns()) * 1e-9)))
            stopped_by = stop.signal
            if stopped_by is not None:
                now = time.monotonic_ns()
                if now - row_start > 1e9:  # the part-row up to Ctrl-C
                    rows.append(_row(len(rows), t0, now, row_start, tally, peaks, sampler, tail, browser))
                    print(row_line(rows[-1], n_rows), flush=True)
                    rows_end = now
        except ChildError as exc:
            error = str(exc)
            print(f"soak: stopped: {exc}", file=sys.stderr, flush=True)
        finally:
            if observers is not None:
                try:
                    seen = observers.stop()
                except RuntimeError as exc:
                    print(f"soak: stall observers: {exc}", file=sys.stderr, flush=True)
                    observers.close()
            _stop_children(children)
            for sub in subs:
                sub.undeclare()
    if cfg.stall_s > 0 and stopped_by is None and not error:
        print(f"soak: the machine's own stalls again, {cfg.stall_s:g} s ...", flush=True)
        stalls["after"] = measure_stalls(cfg.stall_s, rt=cfg.rt)
    recording = None
    if cfg.record is not None and cfg.record.exists():
        print(f"soak: reading {cfg.record} back ...", flush=True)
        recording = check_recording(cfg.record)
    if seen is not None:
        add_observed_stalls(rows, t0, seen)
    summary = summarize(rows, cfg.warmup_s)
    # trips once the rows had ended, while the soak stopped its processes (the page first)
    summary["reflex_trips_at_stop"] = (
        sum(1 for _, trip, _ in tally.trips if trip >= rows_end) if rows_end is not None else 0
    )
    if seen is not None:
        summary["observed_stalls"] = observed_summary(seen, tally.trips, t0)
    summary["scenario_restarts"] = {"sent": restarts_sent, "seen_in_health": tally.restarts}
    if stalls:
        summary["machine_stalls"] = stalls
    summary["recovers_sent"] = {
        "before_rows": recoveries_at_start,
        "during_rows": recovery.sent - recoveries_at_start,
    }
    page_live = None
    if browser is not None:
        out = browser.output()
        page_live = True if END_LIVE_LINE in out else False if END_DEAD_LINE in out else None
        plots = plots_at_end(out)
        summary["page_plots_at_end"] = plots
        if page_live and plots is not None:  # the banner says live: so must every chart on screen
            page_live = plots["shown"] > 0 and plots["live"] == plots["shown"]
        summary["page_screenshot"] = str(cfg.screenshot_path) if cfg.screenshot_path.exists() else None
    checks = goals(summary, recording, page_live)
    print("\n".join(["", *summary_lines(summary, recording, checks)]), flush=True)
    completed = not error and stopped_by is None and bool(rows)
    if rows:
        write_figure(rows, cfg.figure_path, f"rabic bench soak: {cfg.model} scenario {scenario.name}")
        print(f"figure: {cfg.figure_path}")
    result = {
        "model": cfg.model,
        "scenario": scenario.name,
        "minutes": cfg.minutes,
        "row_seconds": cfg.row_s,
        "rt": cfg.rt,
        "idle_poll": cfg.idle_poll,
        "dashboard": cfg.dashboard,
        "completed": completed,
        "stopped_by_signal": stopped_by,
        "error": error,
        "cpus": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "figure": str(cfg.figure_path) if rows else None,
        "summary": summary,
        "goals": checks,
        "recording": recording,
        "rows": rows,
    }
    write_json(result, cfg.json_path, echo=False)
    return result
