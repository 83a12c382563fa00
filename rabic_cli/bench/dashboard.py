"""`rabic bench loop --dashboard`: the loop of :func:`rabic_cli.bench.loop.measure_loop`
with a dashboard and one headless browser attached.

Pinning: a browser rendering WebGL in software (SwiftShader) wants ~1.5 cores. It is
confined to CPU 0 and niced (+10), together with the dashboard (also niced: neither is on
the loop's path), by starting them under ``taskset -c 0 nice -n 10``, which every thread
and child process inherits (the browser side is a helper process, ``python -m
dashboard.headless URL``, whose Playwright driver and chromium processes all
inherit it). The emulator and the controller are left unpinned, exactly as in
``measure_loop``, so the two runs differ only by the dashboard and the browser: the
scheduler keeps them mostly on the other CPU(s), and when they wake on CPU 0 they preempt
the niced browser at once. (Pinning both loop processes to the one remaining CPU of a
2-CPU machine was measured first: their spin-waits then starve each other and the
communication reflex trips within a second.)

Besides the whole-run figures (the emulator's ``--stats`` file, as ``measure_loop``
reports them), ``window`` gives the misses of the measurement window alone (from the
robot's cumulative ``health`` counters at its start and end), which leaves out the
page's start-up (its shader compilation is a multi-second CPU burst).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import zenoh

from dashboard.headless import READY_LINE, require_chromium
from rabic_cli.bench.results import (
    LoopBenchConfig,
    bench_hub,
    cpu_percent,
    loop_children,
    loop_figures,
    tree_cpu_s,
)
from rabic_cli.bench.stalls import Observed, Observers, stalls_during_loop
from rabic_contract.codec import decode_health
from rabic_contract.errors import DecodeError
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import HealthMsg
from rabic_contract.proc import Child, rabic_argv, stop_all
from rabic_contract.zenoh_config import ZenohOptions, open_session

LISTENING = re.compile(r"^dashboard listening on http://([\d.]+):(\d+)$", re.MULTILINE)
"""The line `rabic dashboard` prints with the address it bound."""

UI_NICE = 10
"""Niceness of the browser and the dashboard in the benchmark."""


def ui_cpus(allowed: set[int]) -> list[int]:
    """The CPU(s) for the browser and the dashboard: the lowest allowed one."""
    return [min(allowed)]


def pinned(cpus: list[int], argv: list[str]) -> list[str]:
    """``argv`` under ``taskset -c CPUS nice -n UI_NICE`` (as far as those tools exist)."""
    prefix: list[str] = []
    if shutil.which("taskset") is not None:
        prefix += ["taskset", "-c", ",".join(str(c) for c in cpus)]
    if shutil.which("nice") is not None:
        prefix += ["nice", "-n", str(UI_NICE)]
    return [*prefix, *argv]


def measure_with_dashboard(cfg: LoopBenchConfig, workdir: Path) -> dict[str, Any]:
    """One closed-loop run with ``rabic dashboard`` and a headless chromium attached.

    Returns the keys of :func:`rabic_cli.bench.loop.measure_loop` (``cpu_percent`` adds
    ``dashboard`` and ``browser``), plus ``window`` (misses in the measurement window),
    ``pinning`` and ``page_ready_s``.
    """
    require_chromium()
    hub = bench_hub(cfg.transport, workdir)
    stats = workdir / "stats.npz"
    allowed = os.sched_getaffinity(0)
    ui = ui_cpus(allowed)
    dash = Child(
        "dashboard",
        pinned(ui, rabic_argv("dashboard", "--robot", cfg.model, "--port", "0", "--hub", hub)),
        workdir / "dashboard.log",
    )
    children: list[Child] = [*loop_children(cfg, hub, stats, workdir), dash]
    last: list[HealthMsg | None] = [None]

    def on_health(sample: zenoh.Sample) -> None:
        with contextlib.suppress(DecodeError):
            last[0] = decode_health(sample.payload.to_bytes())

    observers: Observers | None = None
    seen: Observed | None = None
    t_start = time.monotonic()
    try:
        with open_session(ZenohOptions(hub_endpoint=hub)) as session:
            sub = session.declare_subscriber(RobotKeys.for_robot(cfg.model).health, on_health)
            try:
                for c in children:
                    c.start()
                m = dash.wait_for(LISTENING, 60.0)
                url = f"http://{m.group(1)}:{m.group(2)}/"
                browser = Child(
                    "browser",
                    pinned(ui, [sys.executable, "-m", "dashboard.headless", url]),
                    workdir / "browser.log",
                )
                children.append(browser)
                browser.start()
                browser.wait_for(READY_LINE, 120.0)
                page_ready_s = time.monotonic() - t_start
                time.sleep(2.0)  # the page's first frames (shader compilation) settle
                procs = {c.name: psutil.Process(c.pid) for c in children}
                observers = Observers(cfg.seconds) if cfg.observe_stalls else None
                h0 = last[0]
                c0 = {name: tree_cpu_s(p) for name, p in procs.items()}
                w0 = time.monotonic()
                time.sleep(cfg.seconds)
                c1 = {name: tree_cpu_s(p) for name, p in procs.items()}
                wall = time.monotonic() - w0
                h1 = last[0]
                seen = observers.result() if observers is not None else None
            finally:
                if observers is not None:
                    observers.close()
                stop_all(children, timeout_s=10)
                time.sleep(0.2)
                sub.undeclare()
    finally:
        stop_all(children, timeout_s=10)
    window: dict[str, Any] = {"cycles": None, "misses": None, "miss_rate": None}
    if h0 is not None and h1 is not None and h1.cycles >= h0.cycles:
        d_cycles, d_misses = h1.cycles - h0.cycles, h1.misses - h0.misses
        window = {
            "cycles": d_cycles,
            "misses": d_misses,
            "miss_rate": round(d_misses / d_cycles, 6) if d_cycles else None,
            "reflex_at_end": h1.reflex,
        }
    return {
        "seconds": cfg.seconds,
        "model": cfg.model,
        "rt": cfg.rt,
        **loop_figures(stats),
        "cpu_percent": cpu_percent(c0, c1, wall),
        "window": window,
        **stalls_during_loop(stats, seen),
        "page_ready_s": round(page_ready_s, 1),
        "pinning": {
            "cpus": sorted(allowed),
            "browser_and_dashboard": ui,
            "browser_and_dashboard_nice": UI_NICE,
            "emulator_and_controller": "unpinned, as in measure_loop"
            + (" (--rt: as measure_loop)" if cfg.rt else ""),
            "how": " ".join(pinned(ui, [])) + " at exec (inherited by every thread and child process)",
        },
    }
