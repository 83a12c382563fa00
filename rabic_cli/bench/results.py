"""What the closed-loop benchmarks share: the loop they measure (:class:`LoopBenchConfig`,
:func:`loop_children`) and what they report, computed one way: the deadline counters and
the round-trip / jitter percentiles from the emulator's ``--stats`` file, and CPU time."""

from __future__ import annotations

import contextlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from rabic_cli.common import loop_rt_argv
from rabic_contract.clock import summarize_us
from rabic_contract.messages import HealthMsg
from rabic_contract.proc import Child, free_port, rabic_argv
from robot_runtime.deadline import DeadlineMonitor


@dataclass(frozen=True)
class LoopBenchConfig:
    """What to measure."""

    seconds: float = 60.0
    model: str = "fr3"
    json_path: str | None = None
    rt: bool = True
    dashboard: bool = False
    zenoh_cfg: tuple[str, ...] = ()
    load: int = 0
    transport: str = "tcp"
    observe_stalls: bool = False
    idle_poll: bool = True


HUB_TRANSPORTS = ("tcp", "unixsock")
"""How the benchmarks' processes meet on one host: a TCP loopback port, or a Unix socket."""


def bench_hub(transport: str, workdir: Path) -> str:
    """A fresh hub endpoint for one measured run: a free loopback TCP port, or a Unix socket
    in ``workdir`` (zenoh's ``unixsock-stream`` link)."""
    if transport == "unixsock":
        return f"unixsock-stream/{workdir / f'hub-{next(_HUB_IDS)}.sock'}"
    return f"tcp/127.0.0.1:{free_port()}"


_HUB_IDS = itertools.count()


def loop_children(
    cfg: LoopBenchConfig, hub: str, stats: Path | None, workdir: Path | None = None
) -> list[Child]:
    """The emulator (writing ``stats``, if given) and the controller (then writing its step
    times to :func:`controller_stats_path`) of one measured loop; with ``workdir`` their
    output goes to log files there."""
    rt_emu, rt_ctl = loop_rt_argv(cfg.rt, cfg.idle_poll)  # as `rabic up`
    cfg_args = [a for item in cfg.zenoh_cfg for a in ("--cfg", item)]

    def log_file(name: str) -> Path | None:
        return None if workdir is None else workdir / f"{name}.log"

    stats_args = [] if stats is None else ["--stats", str(stats)]
    ctl_stats = [] if stats is None else ["--stats", str(controller_stats_path(stats))]
    emu_argv = rabic_argv("emulator", "--model", cfg.model, *stats_args, "--hub", hub, *rt_emu)
    ctl_argv = rabic_argv("controller", "--robot", cfg.model, "--hub", hub, *rt_ctl, *ctl_stats)
    return [
        Child("emulator", [*emu_argv, *cfg_args], log_file("emulator")),
        Child("controller", [*ctl_argv, *cfg_args], log_file("controller")),
    ]


def save_stats(path: str | Path, monitor: DeadlineMonitor, health: HealthMsg) -> None:
    """The emulator's ``--stats`` file: every round-trip and jitter sample of the run, the
    time of every miss (:meth:`~robot_runtime.deadline.DeadlineMonitor.keep_all_samples`) and
    the final counters.

    Raises:
        ValueError: the monitor was not keeping all samples.
    """
    if monitor.rtt_log is None or monitor.jitter_log is None or monitor.miss_log is None:
        raise ValueError("the deadline monitor was not keeping all samples (keep_all_samples)")
    counters = {
        "cycles": health.cycles,
        "misses": health.misses,
        "stale": health.stale,
        "rejected": health.rejected,
        "consecutive_misses_max": health.consecutive_misses_max,
        "success_rate_min": health.success_rate_min,
        "reflex_trips": monitor.reflex_trips,
    }
    np.savez(
        path,
        rtt_us=np.array(monitor.rtt_log.samples()),
        jitter_us=np.array(monitor.jitter_log.samples()),
        miss_ns=np.array(monitor.miss_log, dtype=np.int64),
        counters=np.array(json.dumps(counters)),
    )


def controller_stats_path(stats: Path) -> Path:
    """Where the controller of a loop whose emulator writes ``stats`` saves its step times
    (`rabic controller --stats`)."""
    return stats.with_name(f"{stats.stem}-controller.npz")


def loop_figures(stats_file: Path) -> dict[str, Any]:
    """The deadline figures of one run, from the emulator's ``--stats`` file: cycles,
    misses (and rate), stale commands, reflex trips, minimum success rate, longest run of
    misses, and round trip and tick jitter percentiles [µs] over the whole run; and, from
    the controller's file next to it, the percentiles of its control step
    (``controller_step_us``: state received → command sent; None if it wrote none)."""
    with np.load(stats_file) as z:
        rtt = z["rtt_us"]
        jitter = z["jitter_us"]
        counters = json.loads(str(z["counters"]))
    cycles = int(counters["cycles"])
    step = None
    ctl = controller_stats_path(stats_file)
    if ctl.exists():
        with np.load(ctl) as z:
            step = summarize_us(z["step_us"]).as_dict()
    return {
        "cycles": cycles,
        "misses": int(counters["misses"]),
        "miss_rate": round(counters["misses"] / cycles, 6) if cycles else None,
        "stale": int(counters["stale"]),
        "reflex_trips": int(counters["reflex_trips"]),
        "success_rate_min": counters["success_rate_min"],
        "consecutive_misses_max": counters["consecutive_misses_max"],
        "rtt_us": summarize_us(rtt).as_dict(),
        "jitter_us": summarize_us(jitter).as_dict(),
        "controller_step_us": step,
    }


def cpu_s(p: psutil.Process) -> float:
    """CPU seconds (user + system) of one process."""
    t = p.cpu_times()
    return float(t.user + t.system)


def tree_cpu_s(root: psutil.Process) -> float:
    """CPU seconds of a process and all its descendants (those alive now)."""
    total = 0.0
    with contextlib.suppress(psutil.Error):
        for p in [root, *root.children(recursive=True)]:
            with contextlib.suppress(psutil.Error):
                total += cpu_s(p)
    return total


def cpu_percent(c0: dict[str, float], c1: dict[str, float], wall_s: float) -> dict[str, float]:
    """Per name: % of one core between two CPU-seconds snapshots ``wall_s`` apart."""
    return {name: round(100.0 * (c1[name] - c0[name]) / wall_s, 1) for name in c0}


def write_json(result: dict[str, Any], path: str | None, *, echo: bool = True) -> None:
    """Print (``echo``) the figures as JSON, and write them to ``path`` if given."""
    text = json.dumps(result, indent=2)
    if echo:
        print(text)
    if path:
        Path(path).write_text(text + "\n")
