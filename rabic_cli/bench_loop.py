"""`rabic bench loop`: the real closed loop at 1 kHz with separate processes, plus a raw-UDP
baseline measured in the same run."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from rabic_cli.procs import Child, rabic_argv, stop_all
from rabic_cli.udp_baseline import ping
from rabic_scenarios.lockstep import free_port

log = logging.getLogger("rabic.bench")

STATE_BYTES = {"fr3": 659, "wmm": 803}  # encoded state size (ping)
COMMAND_BYTES = {"fr3": 151, "wmm": 167}  # encoded command size (pong)


@dataclass(frozen=True)
class LoopBenchConfig:
    """What to measure."""

    seconds: float = 60.0
    model: str = "fr3"
    json_path: str | None = None
    rt: bool = False
    dashboard: bool = False
    zenoh_cfg: tuple[str, ...] = ()


def _pct(a: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    return [round(float(v), 1) for v in np.percentile(a, qs)] if a.size else [0.0] * len(qs)


def _cpu(p: psutil.Process) -> float:
    t = p.cpu_times()
    return float(t.user + t.system)


def measure_loop(cfg: LoopBenchConfig, workdir: Path, extra_args: tuple[str, ...] = ()) -> dict[str, Any]:
    """One closed-loop run: emulator + controller, real time, ``cfg.seconds`` long."""
    hub = f"tcp/127.0.0.1:{free_port()}"
    stats = workdir / "stats.npz"
    rt_emu = ["--rt", "--cpus", "1"] if cfg.rt else []
    rt_ctl = ["--rt", "--cpus", "0"] if cfg.rt else []
    emu = Child(
        "emulator",
        rabic_argv("emulator", "--model", cfg.model, "--stats", str(stats), "--hub", hub, *rt_emu),
    )
    ctl = Child("controller", rabic_argv("controller", "--robot", cfg.model, "--hub", hub, *rt_ctl))
    children = [emu, ctl]
    try:
        emu.start()
        ctl.start()
        time.sleep(2.0)  # discovery, meta, lease (the loop counts only once driven)
        pe, pc = psutil.Process(emu.pid), psutil.Process(ctl.pid)
        c0 = (_cpu(pe), _cpu(pc), time.monotonic())
        time.sleep(cfg.seconds)
        c1 = (_cpu(pe), _cpu(pc), time.monotonic())
    finally:
        stop_all(children, timeout_s=10)
    wall = c1[2] - c0[2]
    with np.load(stats) as z:
        rtt = z["rtt_us"]
        jitter = z["jitter_us"]
        counters = json.loads(str(z["counters"]))
    p50, p90, p99, p999 = _pct(rtt, (50, 90, 99, 99.9))
    j99 = _pct(jitter, (99,))[0]
    cycles = int(counters["cycles"])
    return {
        "seconds": cfg.seconds,
        "model": cfg.model,
        "rt": cfg.rt,
        "zenoh_cfg": list(cfg.zenoh_cfg),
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
        "jitter_us": {"p99": j99, "max": round(float(jitter.max()), 1) if jitter.size else 0.0},
        "cpu_percent": {
            "emulator": round(100.0 * (c1[0] - c0[0]) / wall, 1),
            "controller": round(100.0 * (c1[1] - c0[1]) / wall, 1),
        },
    }


def measure_udp(model: str, seconds: float) -> dict[str, float]:
    """The raw-UDP ping-pong with the loop's payload sizes."""
    port = free_port()
    echo = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rabic_cli.udp_baseline",
            "echo",
            str(port),
            str(COMMAND_BYTES[model]),
        ]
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
    p50, p99 = _pct(rtt, (50, 99))
    return {"p50": p50, "p99": p99}


def run(cfg: LoopBenchConfig) -> int:
    """Print and optionally write the figures."""
    with tempfile.TemporaryDirectory(prefix="rabic-bench-") as tmp:
        result = measure_loop(cfg, Path(tmp))
    udp = measure_udp(cfg.model, min(cfg.seconds, 20.0))
    result["udp_baseline_rtt_us"] = udp
    result["rtt_p50_ratio_vs_udp"] = round(result["rtt_us"]["p50"] / udp["p50"], 2) if udp["p50"] else None
    if cfg.dashboard:
        from rabic_cli.bench_dashboard import measure_with_dashboard

        with tempfile.TemporaryDirectory(prefix="rabic-bench-") as tmp:
            result = {
                "without_dashboard": result,
                "with_dashboard": measure_with_dashboard(cfg, Path(tmp)),
            }
    print(json.dumps(result, indent=2))
    if cfg.json_path:
        Path(cfg.json_path).write_text(json.dumps(result, indent=2) + "\n")
    return 0
