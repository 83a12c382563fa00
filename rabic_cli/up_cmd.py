"""`rabic up`: emulator, controller (and dashboard, Foxglove server, recorder) as separate
processes, one summary."""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import threading
import time
from dataclasses import dataclass, field
from types import FrameType

import zenoh

from rabic_cli.common import loop_rt_argv, wait_recorder
from rabic_contract.codec import decode_health
from rabic_contract.errors import DecodeError
from rabic_contract.keys import RobotKeys
from rabic_contract.messages import HealthMsg
from rabic_contract.proc import Child, rabic_argv, stop_all, wait_any
from rabic_contract.rt import add_rt_switch
from rabic_contract.zenoh_config import (
    DEFAULT_HUB_ENDPOINT,
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_argv,
)
from rabic_scenarios.catalog import scenario_for

log = logging.getLogger("rabic.up")


@dataclass(frozen=True)
class UpConfig:
    """What `rabic up` was asked to run.

    Attributes:
        zenoh_argv: zenoh options for every child (empty: the local default hub).
        rt: real-time scheduling for both loops, each pinned to its own CPU (the default).
        idle_poll: with ``rt``, the loops' pinned CPUs poll instead of halting where they
            cannot be told to (:mod:`rabic_contract.idle_poll`); False: ``--no-idle-poll``.
        duration_s: stop by itself after this long (None: until Ctrl-C / SIGTERM).
    """

    model: str = "fr3"
    robot_id: str | None = None
    scenario: str | None = None
    controller: str = "rabic"
    dashboard: bool = True
    rt: bool = True
    idle_poll: bool = True
    duration_s: float | None = None
    zenoh_argv: list[str] = field(default_factory=list)
    record: str | None = None
    dashboard_port: int = 8080
    foxglove: bool = False
    foxglove_port: int = 8765


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic up`."""
    parser.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    parser.add_argument("--robot", help="robot id (default: the model name)")
    parser.add_argument("--scenario", help="scenario (default: D on the FR3, B.3 on the WMM)")
    parser.add_argument("--controller", choices=("rabic", "pd"), default="rabic")
    parser.add_argument("--no-dashboard", action="store_true")
    parser.add_argument("--port", type=int, default=8080, help="dashboard port")
    add_rt_switch(parser, "real time for emulator and controller, each on its own CPU")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--record", help="record every message to this MCAP file")
    parser.add_argument(
        "--foxglove", action="store_true", help="also serve the robot live to Foxglove (rabic foxglove)"
    )
    parser.add_argument("--foxglove-port", type=int, default=8765, help="Foxglove WebSocket port")
    parser.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(parser)


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic up`."""
    return up(
        UpConfig(
            model=ns.model,
            robot_id=ns.robot,
            scenario=ns.scenario,
            controller=ns.controller,
            dashboard=not ns.no_dashboard,
            rt=ns.rt,
            idle_poll=ns.idle_poll,
            duration_s=ns.duration,
            zenoh_argv=zenoh_argv(ns),
            record=ns.record,
            dashboard_port=ns.port,
            foxglove=ns.foxglove,
            foxglove_port=ns.foxglove_port,
        )
    )


def _hub_of(argv: list[str]) -> str:
    if "--hub" in argv:
        return argv[argv.index("--hub") + 1]
    return DEFAULT_HUB_ENDPOINT


def summary_lines(h: HealthMsg | None, seconds: float) -> list[str]:
    """The one-screen deadline-health summary."""
    if h is None:
        return ["no health message received from the robot"]
    rate = 100.0 * h.misses / h.cycles if h.cycles else 0.0
    rej = ", ".join(f"{k} {v}" for k, v in sorted(h.rejected.items())) or "none"
    return [
        f"ran {seconds:.1f} s: {h.cycles} cycles at 1 kHz",
        f"misses {h.misses} ({rate:.3f} %), stale {h.stale}, rejected: {rej}",
        f"consecutive misses max {h.consecutive_misses_max}, success rate min {h.success_rate_min:.2f}",
        f"round trip µs: p50 {h.rtt_us.p50_us:.0f}  p90 {h.rtt_us.p90_us:.0f}  "
        f"p99 {h.rtt_us.p99_us:.0f}  p99.9 {h.rtt_us.p999_us:.0f}  max {h.rtt_us.max_us:.0f} (last 2 s)",
        f"tick jitter µs: p99 {h.jitter_us.p99_us:.0f}  max {h.jitter_us.max_us:.0f}",
        f"reflex: {h.reflex_reason or 'none'}, mode {h.mode}, lease {h.lease_holder or 'free'}",
    ]


def up(cfg: UpConfig) -> int:
    """Start everything, print what runs where, stop all cleanly on a signal."""
    scenario = scenario_for(cfg.model, cfg.scenario)
    robot = cfg.robot_id or cfg.model
    zargs = list(cfg.zenoh_argv)
    hub = _hub_of(zargs)
    rt_emu, rt_ctl = loop_rt_argv(cfg.rt, cfg.idle_poll)
    children = [
        Child(
            "emulator",
            rabic_argv(
                "emulator",
                "--model",
                scenario.model,
                "--robot",
                robot,
                "--scenario",
                scenario.name,
                *rt_emu,
                *zargs,
            ),
        ),
        Child(
            "controller",
            rabic_argv(
                "controller",
                "--robot",
                robot,
                "--controller",
                cfg.controller,
                "--scenario",
                scenario.name,
                *rt_ctl,
                *zargs,
            ),
        ),
    ]
    port = cfg.dashboard_port
    if cfg.dashboard:
        children.append(
            Child("dashboard", rabic_argv("dashboard", "--robot", robot, "--port", str(port), *zargs))
        )
    if cfg.foxglove:
        children.append(
            Child(
                "foxglove",
                rabic_argv("foxglove", "--robot", robot, "--port", str(cfg.foxglove_port), *zargs),
            )
        )
    if cfg.record:  # started right after the robot (its hub), stopped last: the whole run
        children.insert(
            1, Child("recorder", rabic_argv("record", "--robot", robot, "--out", cfg.record, *zargs))
        )
    role = {c.name: c for c in children}
    recorder = role.get("recorder")
    stop_order = [] if recorder is None else [recorder]  # stop_all stops the list's end first
    stop_order += [c for c in children if c is not recorder]
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del frame
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    last: list[HealthMsg | None] = [None]
    health_key = RobotKeys.for_robot(robot).health

    def on_health(sample: zenoh.Sample) -> None:
        with contextlib.suppress(DecodeError):
            last[0] = decode_health(sample.payload.to_bytes())

    t0 = time.monotonic()
    session_opts = (
        ZenohOptions(hub_endpoint=hub)
        if "--config" not in zargs
        else ZenohOptions(config_file=zargs[zargs.index("--config") + 1])
    )
    try:
        with open_session(session_opts) as session:
            sub = session.declare_subscriber(health_key, on_health)
            for c in children:
                c.start()
                if c.name == "emulator":
                    time.sleep(0.2)  # let the hub listen first (the others retry anyway)
                if c is recorder:
                    wait_recorder(session, robot, recorder)
            print(f"rabic up: scenario {scenario.name} ({scenario.description})")
            emu = role["emulator"]
            print(f"  emulator   pid {emu.pid}: {scenario.model} robot {robot!r}, zenoh hub {hub}")
            print(f"  controller pid {role['controller'].pid}: {cfg.controller}")
            if cfg.dashboard:
                print(f"  dashboard  pid {role['dashboard'].pid}: http://127.0.0.1:{port}")
            if cfg.foxglove:
                print(f"  foxglove   pid {role['foxglove'].pid}: ws://127.0.0.1:{cfg.foxglove_port}")
            if cfg.record:
                print(f"  recorder   pid {role['recorder'].pid}: {cfg.record}")
            print("  Ctrl-C stops everything", flush=True)
            until = None if cfg.duration_s is None else t0 + cfg.duration_s
            while not stop.is_set():
                gone = wait_any(children, until=min(time.monotonic() + 0.5, until or float("inf")))
                if gone is not None:
                    log.error(
                        "%s exited (code %s): stopping everything",
                        gone.name,
                        gone.proc.returncode if gone.proc else None,
                    )
                    break
                if until is not None and time.monotonic() >= until:
                    break
            codes = stop_all(stop_order)
            time.sleep(0.3)  # the emulator's final health message
            sub.undeclare()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        stop_all(stop_order)
    print(
        "\n".join(
            [
                "",
                "deadline health:",
                *("  " + line for line in summary_lines(last[0], time.monotonic() - t0)),
            ]
        )
    )
    print("exit codes: " + ", ".join(f"{k} {v}" for k, v in codes.items()))
    return 0
