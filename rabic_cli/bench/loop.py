"""`rabic bench loop`: the real closed loop at 1 kHz with separate processes, plus, in the same
run, the bare Zenoh floor, a raw-UDP baseline and the machine's own stalls (and, with
``--dashboard``, the same loop with a dashboard and a headless browser attached)."""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

from rabic_cli.bench.results import (
    HUB_TRANSPORTS,
    LoopBenchConfig,
    bench_hub,
    cpu_percent,
    cpu_s,
    loop_children,
    loop_figures,
    write_json,
)
from rabic_cli.bench.stalls import Observers, measure_stalls, stalls_during_loop
from rabic_cli.bench.udp import ping
from rabic_contract.clock import summarize_us
from rabic_contract.proc import Child, free_port, stop_all
from rabic_contract.rt import add_rt_switch, kernel_preemption

log = logging.getLogger("rabic.bench")

STATE_BYTES = {"fr3": 659, "wmm": 803}  # encoded state size (ping)
COMMAND_BYTES = {"fr3": 151, "wmm": 167}  # encoded command size (pong)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic bench loop`."""
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    parser.add_argument("--json", help="write the figures to this file")
    add_rt_switch(parser, "real time for emulator and controller, each on its own CPU")
    parser.add_argument("--dashboard", action="store_true", help="also run with dashboard + browser")
    parser.add_argument(
        "--load", type=int, default=0, help="N busy processes at normal priority during every measurement"
    )
    parser.add_argument("--cfg", action="append", default=[], help="zenoh KEY:VALUE for both processes")
    parser.add_argument(
        "--transport",
        choices=HUB_TRANSPORTS,
        default="tcp",
        help="how the processes meet, for the loop and its Zenoh floor alike: a TCP loopback port "
        "(default) or a Unix socket (zenoh's unixsock-stream)",
    )
    parser.add_argument(
        "--observe-stalls",
        action="store_true",
        help="watch every CPU for stalls during the loop (a 1 kHz observer above the loop's "
        "priority, ~2 %% of each CPU) and count the misses that had one in their cycle",
    )
    parser.add_argument("--verbose", action="store_true")


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic bench loop`."""
    return bench(
        LoopBenchConfig(
            seconds=ns.seconds,
            model=ns.model,
            json_path=ns.json,
            rt=ns.rt,
            dashboard=ns.dashboard,
            zenoh_cfg=tuple(ns.cfg),
            load=ns.load,
            transport=ns.transport,
            observe_stalls=ns.observe_stalls,
            idle_poll=ns.idle_poll,
        )
    )


def measure_loop(cfg: LoopBenchConfig, workdir: Path) -> dict[str, Any]:
    """One closed-loop run: emulator + controller, real time, ``cfg.seconds`` long."""
    stats = workdir / "stats.npz"
    children = loop_children(cfg, bench_hub(cfg.transport, workdir), stats)
    observers: Observers | None = None
    seen = None
    try:
        for c in children:
            c.start()
        time.sleep(2.0)  # discovery, meta, lease (the loop counts only once driven)
        procs = {c.name: psutil.Process(c.pid) for c in children}
        observers = Observers(cfg.seconds) if cfg.observe_stalls else None
        c0 = {name: cpu_s(p) for name, p in procs.items()}
        w0 = time.monotonic()
        time.sleep(cfg.seconds)
        c1 = {name: cpu_s(p) for name, p in procs.items()}
        wall = time.monotonic() - w0
        seen = observers.result() if observers is not None else None
    finally:
        if observers is not None:
            observers.close()
        stop_all(children, timeout_s=10)
    extra = stalls_during_loop(stats, seen)
    return {
        "seconds": cfg.seconds,
        "model": cfg.model,
        "rt": cfg.rt,
        "idle_poll": cfg.idle_poll,
        "zenoh_cfg": list(cfg.zenoh_cfg),
        "transport": cfg.transport,
        **loop_figures(stats),
        "cpu_percent": cpu_percent(c0, c1, wall),
        **extra,
    }


def measure_udp(model: str, seconds: float) -> dict[str, Any]:
    """The raw-UDP ping-pong with the loop's payload sizes."""
    port = free_port()
    echo = subprocess.Popen(
        [sys.executable, "-m", "rabic_cli.bench.udp", "echo", str(port), str(COMMAND_BYTES[model])]
    )
    try:
        time.sleep(0.5)
        rtt = ping(port, STATE_BYTES[model], seconds)
    finally:
        try:
            echo.wait(timeout=5)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait()
    return summarize_us(rtt).as_dict()


def busy_load(n: int) -> list[Child]:
    """``n`` processes spinning at normal priority (what else a machine may be doing)."""
    return [Child(f"load-{i}", [sys.executable, "-c", "while True: pass"]).start() for i in range(n)]


def bench(cfg: LoopBenchConfig) -> int:
    """Print and optionally write the figures: the loop, then, in the same minutes and under
    the same load, the bare Zenoh floor, the raw-UDP baseline and the machine's stalls
    (:mod:`rabic_cli.bench.stalls`: about the miss rate the machine alone causes)."""
    from rabic_cli.bench.floor import measure_floor

    load = busy_load(cfg.load)
    try:
        with tempfile.TemporaryDirectory(prefix="rabic-bench-") as tmp:
            result = measure_loop(cfg, Path(tmp))
            side_s = min(cfg.seconds, 20.0)
            floor = measure_floor(
                side_s,
                STATE_BYTES[cfg.model],
                COMMAND_BYTES[cfg.model],
                Path(tmp),
                rt=cfg.rt,
                hub=bench_hub(cfg.transport, Path(tmp)),
            )
        udp = measure_udp(cfg.model, side_s)
        stalls = measure_stalls(side_s, rt=cfg.rt)
        result["load_processes"] = cfg.load
        result["zenoh_floor_rtt_us"] = floor
        result["rtt_p50_ratio_vs_floor"] = (
            round(result["rtt_us"]["p50"] / floor["p50"], 2) if floor["p50"] else None
        )
        step = result["controller_step_us"]
        if floor["p50"] and step is not None:  # the round trip = the floor + the control step + the rest
            result["rtt_p50_breakdown_us"] = {
                "zenoh_floor": floor["p50"],
                "controller_step": step["p50"],
                "rest": round(result["rtt_us"]["p50"] - floor["p50"] - step["p50"], 1),
            }
        result["udp_baseline_rtt_us"] = udp
        result["rtt_p50_ratio_vs_udp"] = (
            round(result["rtt_us"]["p50"] / udp["p50"], 2) if udp["p50"] else None
        )
        result["machine_stalls"] = stalls
        rate = stalls["stalled_period_rate"]
        result["miss_rate_vs_stalled_periods"] = (
            round(result["miss_rate"] / rate, 2) if rate and result["miss_rate"] is not None else None
        )
        if cfg.dashboard:
            from rabic_cli.bench.dashboard import measure_with_dashboard

            with tempfile.TemporaryDirectory(prefix="rabic-bench-") as tmp:
                result = {
                    "without_dashboard": result,
                    "with_dashboard": measure_with_dashboard(cfg, Path(tmp)),
                }
    finally:
        stop_all(load, timeout_s=2)
    result["loadavg"] = list(os.getloadavg())
    result["kernel_preemption"] = kernel_preemption()  # under none/voluntary, RT wake-ups wait for the kernel
    write_json(result, cfg.json_path)
    return 0
