"""`rabic bench loop --dashboard`: the loop of :func:`rabic_cli.bench_loop.measure_loop`
with a dashboard and one headless browser attached.

Pinning: a browser rendering WebGL in software (SwiftShader) wants ~1.5 cores. It is
confined to CPU 0 and niced (+10), together with the dashboard (also niced: neither is on
the loop's path), by starting them under ``taskset -c 0 nice -n 10``, which every thread
and child process inherits (the browser side is a helper process, ``python -m
rabic_cli.bench_dashboard browse URL``, whose Playwright driver and chromium processes all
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

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import zenoh

from rabic_cli.bench_loop import LoopBenchConfig, _cpu, _pct
from rabic_cli.procs import Child, rabic_argv, stop_all
from rabic_contract.codec import decode_health
from rabic_contract.errors import DecodeError, RabicError
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import HealthMsg
from rabic_contract.zenoh_config import ZenohOptions, open_session
from rabic_scenarios.lockstep import free_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
READY_LINE = "browser page live"
_LISTENING = re.compile(r"^dashboard listening on http://([\d.]+):(\d+)$", re.MULTILINE)


class BenchError(RabicError, RuntimeError):
    """A benchmark process did not come up."""


UI_NICE = 10
"""Niceness of the browser and the dashboard in the benchmark."""


def ui_cpus(allowed: set[int]) -> list[int]:
    """The CPU(s) for the browser and the dashboard: the lowest allowed one."""
    return [min(allowed)]


def _pinned(cpus: list[int], argv: list[str]) -> list[str]:
    """``argv`` under ``taskset -c CPUS nice -n UI_NICE`` (as far as those tools exist)."""
    prefix: list[str] = []
    if shutil.which("taskset") is not None:
        prefix += ["taskset", "-c", ",".join(str(c) for c in cpus)]
    if shutil.which("nice") is not None:
        prefix += ["nice", "-n", str(UI_NICE)]
    return [*prefix, *argv]


def _tree_cpu_s(root: psutil.Process) -> float:
    """CPU seconds of a process and all its descendants (those alive now)."""
    total = 0.0
    with contextlib.suppress(psutil.Error):
        for p in [root, *root.children(recursive=True)]:
            with contextlib.suppress(psutil.Error):
                total += _cpu(p)
    return total


def _wait_line(path: Path, pattern: str | re.Pattern[str], child: Child, timeout_s: float) -> re.Match[str]:
    rx = re.compile(pattern) if isinstance(pattern, str) else pattern
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = rx.search(path.read_text(errors="replace")) if path.exists() else None
        if m:
            return m
        if not child.alive():
            raise BenchError(
                f"{child.name} exited before {rx.pattern!r}: {path.read_text(errors='replace')[-2000:]}"
            )
        time.sleep(0.1)
    raise BenchError(f"{child.name}: no {rx.pattern!r} within {timeout_s:.0f} s")


class _Logged(Child):
    """A child whose output goes to a file."""

    def __init__(self, name: str, argv: list[str], log_path: Path) -> None:
        super().__init__(name, argv, env={"PYTHONUNBUFFERED": "1"})
        self.log_path = log_path

    def start(self) -> None:
        """Start with stdout and stderr in ``log_path``."""
        with open(self.log_path, "w") as fh:
            self.proc = subprocess.Popen(
                self.argv,
                env={**os.environ, **self.env},
                stdout=fh,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )


def measure_with_dashboard(cfg: LoopBenchConfig, workdir: Path) -> dict[str, Any]:
    """One closed-loop run with ``rabic dashboard`` and a headless chromium attached.

    Returns the keys of :func:`rabic_cli.bench_loop.measure_loop` (``cpu_percent`` adds
    ``dashboard`` and ``browser``), plus ``window`` (misses in the measurement window),
    ``pinning`` and ``page_ready_s``.
    """
    if not os.path.exists(CHROMIUM):
        raise BenchError(f"{CHROMIUM} missing: run deploy/install-system-deps.sh (apt-get install chromium)")
    hub = f"tcp/127.0.0.1:{free_port()}"
    stats = workdir / "stats.npz"
    allowed = os.sched_getaffinity(0)
    ui = ui_cpus(allowed)
    rt_emu = ["--rt", "--cpus", "1"] if cfg.rt else []  # as measure_loop
    rt_ctl = ["--rt", "--cpus", "0"] if cfg.rt else []
    emu = _Logged(
        "emulator",
        rabic_argv("emulator", "--model", cfg.model, "--stats", str(stats), "--hub", hub, *rt_emu),
        workdir / "emulator.log",
    )
    ctl = _Logged(
        "controller",
        rabic_argv("controller", "--robot", cfg.model, "--hub", hub, *rt_ctl),
        workdir / "controller.log",
    )
    dash = _Logged(
        "dashboard",
        _pinned(ui, rabic_argv("dashboard", "--robot", cfg.model, "--port", "0", "--hub", hub)),
        workdir / "dashboard.log",
    )
    children: list[Child] = [emu, ctl, dash]
    last: list[HealthMsg | None] = [None]

    def on_health(sample: zenoh.Sample) -> None:
        with contextlib.suppress(DecodeError):
            last[0] = decode_health(sample.payload.to_bytes())

    t_start = time.monotonic()
    try:
        with open_session(ZenohOptions(hub_endpoint=hub)) as session:
            sub = session.declare_subscriber(RobotKeys.for_robot(cfg.model).health, on_health)
            try:
                for c in children:
                    c.start()
                m = _wait_line(dash.log_path, _LISTENING, dash, 60.0)
                url = f"http://{m.group(1)}:{m.group(2)}/"
                browser = _Logged(
                    "browser",
                    _pinned(ui, [sys.executable, "-m", "rabic_cli.bench_dashboard", "browse", url]),
                    workdir / "browser.log",
                )
                children.append(browser)
                browser.start()
                _wait_line(browser.log_path, READY_LINE, browser, 120.0)
                page_ready_s = time.monotonic() - t_start
                time.sleep(2.0)  # the page's first frames (shader compilation) settle
                procs = {c.name: psutil.Process(c.pid) for c in children}
                h0 = last[0]
                c0 = {name: _tree_cpu_s(p) for name, p in procs.items()}
                w0 = time.monotonic()
                time.sleep(cfg.seconds)
                c1 = {name: _tree_cpu_s(p) for name, p in procs.items()}
                wall = time.monotonic() - w0
                h1 = last[0]
            finally:
                stop_all(children, timeout_s=10)
                time.sleep(0.2)
                sub.undeclare()
    finally:
        stop_all(children, timeout_s=10)
    with np.load(stats) as z:
        rtt = z["rtt_us"]
        jitter = z["jitter_us"]
        counters = json.loads(str(z["counters"]))
    p50, p90, p99, p999 = _pct(rtt, (50, 90, 99, 99.9))
    cycles = int(counters["cycles"])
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
        "cycles": cycles,
        "misses": int(counters["misses"]),
        "miss_rate": round(counters["misses"] / cycles, 6) if cycles else None,
        "stale": int(counters["stale"]),
        "reflex_trips": int(counters["reflex_trips"]),
        "success_rate_min": counters["success_rate_min"],
        "consecutive_misses_max": counters["consecutive_misses_max"],
        "rtt_us": {
            "p50": p50,
            "p90": p90,
            "p99": p99,
            "p999": p999,
            "max": round(float(rtt.max()), 1) if rtt.size else 0.0,
        },
        "jitter_us": {
            "p99": _pct(jitter, (99,))[0],
            "max": round(float(jitter.max()), 1) if jitter.size else 0.0,
        },
        "cpu_percent": {name: round(100.0 * (c1[name] - c0[name]) / wall, 1) for name in c0},
        "window": window,
        "page_ready_s": round(page_ready_s, 1),
        "pinning": {
            "cpus": sorted(allowed),
            "browser_and_dashboard": ui,
            "browser_and_dashboard_nice": UI_NICE,
            "emulator_and_controller": "unpinned, as in measure_loop"
            + (" (--rt: as measure_loop)" if cfg.rt else ""),
            "how": " ".join(_pinned(ui, [])) + " at exec (inherited by every thread and child process)",
        },
    }


def browse(url: str, seconds: float | None) -> int:
    """Open ``url`` in headless Debian chromium and keep it open (until SIGTERM or ``seconds``).

    Prints :data:`READY_LINE` once the page shows the robot and the controller live.
    """
    from playwright.sync_api import sync_playwright

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=list(CHROMIUM_ARGS))
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(url)
            page.wait_for_function(
                "() => { const el = document.querySelector('.rabic-status');"
                " return el !== null && el.dataset.robot === 'live' && el.dataset.controller === 'live'; }",
                timeout=120_000,
                polling=250,
            )
            print(READY_LINE, flush=True)
            stop.wait(seconds)
        finally:
            browser.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m rabic_cli.bench_dashboard browse URL [--seconds S]`` (the benchmark's browser)."""
    p = argparse.ArgumentParser(prog="rabic_cli.bench_dashboard")
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("browse", help="keep one headless chromium page on the dashboard")
    b.add_argument("url")
    b.add_argument("--seconds", type=float, help="close after this long (default: until SIGTERM)")
    ns = p.parse_args(argv)
    return browse(ns.url, ns.seconds)


if __name__ == "__main__":
    sys.exit(main())
