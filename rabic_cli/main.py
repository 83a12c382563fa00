"""The `rabic` command: each subcommand parses its arguments and calls a `run` function."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from rabic_cli.common import setup_logging
from rabic_contract.errors import RabicError
from rabic_contract.rt import parse_cpus
from rabic_contract.zenoh_config import (
    DEFAULT_HUB_ENDPOINT,
    ZenohOptions,
    add_zenoh_arguments,
    options_from_args,
)

Handler = Callable[[argparse.Namespace], int]


def _scenario_list(ns: argparse.Namespace) -> int:
    from rabic_scenarios.catalog import SCENARIOS

    for s in SCENARIOS.values():
        print(
            f"{s.name:4s} {s.model:3s} {s.controller:5s} {s.box_mass_kg:6.3f} kg "
            f"{s.duration_s:5.1f} s  {s.description}"
        )
    return 0


def _scenario_run(ns: argparse.Namespace) -> int:
    from rabic_cli.scenario_cmd import ScenarioRunConfig, run

    return run(
        ScenarioRunConfig(
            name=ns.name,
            out_dir=ns.out,
            no_obstacle=ns.no_obstacle,
            params_file=ns.params,
            duration_s=ns.duration,
            transport=ns.transport,
            write_outputs=not ns.metrics_only,
            zenoh_argv=tuple(_zenoh_argv(ns, shared_only=True)),
        )
    )


def _bench_controller(ns: argparse.Namespace) -> int:
    from rabic_cli.bench_controller import run

    return run(ns.json, ns.iterations)


def _add_rt(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rt", action="store_true", help="SCHED_FIFO + locked memory for the loop thread")
    p.add_argument("--cpus", help="pin the loop thread to these CPUs (e.g. 1)")


def _zenoh(ns: argparse.Namespace) -> ZenohOptions:
    return options_from_args(ns)


def _emulator(ns: argparse.Namespace) -> int:
    from rabic_cli.emulator_cmd import EmulatorRunConfig, run

    setup_logging(ns.verbose)
    return run(
        EmulatorRunConfig(
            model=ns.model,
            robot_id=ns.robot,
            scenario=ns.scenario,
            no_obstacle=ns.no_obstacle,
            realtime=not ns.lockstep,
            steps=ns.steps,
            zenoh=_zenoh(ns),
            log_file=ns.log,
            stats_file=ns.stats,
            arm_gravity_compensation=not ns.no_arm_gravity_compensation,
            miss_limit=ns.miss_limit,
            rt=ns.rt,
            cpus=parse_cpus(ns.cpus),
        )
    )


def _controller(ns: argparse.Namespace) -> int:
    from rabic_cli.controller_cmd import ControllerRunConfig, run

    setup_logging(ns.verbose)
    return run(
        ControllerRunConfig(
            robot_id=ns.robot,
            controller=ns.controller,
            scenario=ns.scenario,
            params_file=ns.params,
            controller_id=ns.id or "",
            zenoh=_zenoh(ns),
            steps=ns.steps,
            meta_timeout_s=ns.meta_timeout,
            log_file=ns.log,
            align_first=not ns.scenario_start,
            rt=ns.rt,
            cpus=parse_cpus(ns.cpus),
        )
    )


def _up(ns: argparse.Namespace) -> int:
    from rabic_cli.up_cmd import UpConfig, run

    setup_logging(ns.verbose)
    return run(
        UpConfig(
            model=ns.model,
            robot_id=ns.robot,
            scenario=ns.scenario,
            controller=ns.controller,
            dashboard=not ns.no_dashboard,
            rt=ns.rt,
            duration_s=ns.duration,
            zenoh_argv=_zenoh_argv(ns),
            record=ns.record,
            dashboard_port=ns.port,
        )
    )


def _zenoh_argv(ns: argparse.Namespace, *, shared_only: bool = False) -> list[str]:
    """The zenoh options given, as arguments for child processes (``shared_only``: only
    ``--config``, ``--connect`` and ``--cfg``, for children that meet at a private hub)."""
    argv: list[str] = []
    if shared_only:
        if ns.zenoh_config:
            argv += ["--config", ns.zenoh_config]
        for e in ns.zenoh_connect:
            argv += ["--connect", e]
        for k, v in ns.zenoh_cfg:
            argv += ["--cfg", f"{k}:{v}"]
        return argv
    if ns.zenoh_mode:
        argv += ["--mode", ns.zenoh_mode]
    for e in ns.zenoh_connect:
        argv += ["--connect", e]
    for e in ns.zenoh_listen:
        argv += ["--listen", e]
    if ns.zenoh_config:
        argv += ["--config", ns.zenoh_config]
    for k, v in ns.zenoh_cfg:
        argv += ["--cfg", f"{k}:{v}"]
    if ns.zenoh_hub_endpoint != DEFAULT_HUB_ENDPOINT:
        argv += ["--hub", ns.zenoh_hub_endpoint]
    return argv


def _router(ns: argparse.Namespace) -> int:
    from rabic_cli.router_cmd import run

    setup_logging(ns.verbose)
    return run(ns.listen, ns.config, ns.cfg)


def _bench_loop(ns: argparse.Namespace) -> int:
    from rabic_cli.bench_loop import LoopBenchConfig, run

    setup_logging(ns.verbose)
    return run(
        LoopBenchConfig(
            seconds=ns.seconds,
            model=ns.model,
            json_path=ns.json,
            rt=ns.rt,
            dashboard=ns.dashboard,
            zenoh_cfg=tuple(ns.cfg),
        )
    )


def _bench_lockstep(ns: argparse.Namespace) -> int:
    from rabic_cli.bench_lockstep import run

    setup_logging(ns.verbose)
    return run(ns.json, ns.seconds, ns.model)


# Subcommands implemented in their own modules: each module has
# ``add_arguments(parser)`` (must not import heavy optional dependencies) and ``run(ns) -> int``.
PLUGINS = (
    ("dashboard", "dashboard.cli", "the viser web dashboard (its own process)"),
    ("bridge", "franka_bridge.cli", "bridges to real robots (bridge franka --robot-ip HOST)"),
    ("record", "rabic_cli.record_cmd", "record every message of a robot to an MCAP file"),
    ("replay", "rabic_cli.replay_cmd", "re-publish an MCAP recording at its pace (or faster)"),
)


def _plugin_runner(module_name: str) -> Handler:
    def handler(ns: argparse.Namespace) -> int:
        module = importlib.import_module(module_name)
        setup_logging(getattr(ns, "verbose", False))
        result: int = module.run(ns)
        return result

    return handler


def _add_plugins(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    for name, module_name, help_text in PLUGINS:
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            continue  # not installed in this checkout
        p = sub.add_parser(name, help=help_text)
        module.add_arguments(p)
        p.set_defaults(func=_plugin_runner(module_name))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(prog="rabic", description="RABIC hardware-in-the-loop service")
    sub = p.add_subparsers(dest="cmd", required=True)

    sc = sub.add_parser("scenario", help="the paper's scenarios A-D")
    scs = sc.add_subparsers(dest="scmd", required=True)
    scs.add_parser("list", help="list the scenarios").set_defaults(func=_scenario_list)
    run = scs.add_parser("run", help="run a scenario (or 'all') and write DIR/NAME/")
    run.add_argument("name", help="A.1 A.2 A.3 B.1 B.2 B.3 C D, or all")
    run.add_argument("--out", default="runs", help="output directory (default: runs)")
    run.add_argument("--no-obstacle", action="store_true", help="remove the obstacle")
    run.add_argument("--params", help="controller parameter TOML instead of the paper's set")
    run.add_argument("--duration", type=float, help="run length [s] instead of the scenario's")
    run.add_argument("--transport", choices=("inprocess", "zenoh"), default="inprocess")
    run.add_argument("--metrics-only", action="store_true", help="skip plots and the MCAP log")
    run.set_defaults(func=_scenario_run)

    run.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(run)

    em = sub.add_parser("emulator", help="a MuJoCo FR3 / WMM behind the robot's Zenoh interface")
    em.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    em.add_argument("--robot", help="robot id in the key expressions (default: the model name)")
    em.add_argument("--scenario", help="scene and initial state of this scenario")
    em.add_argument("--no-obstacle", action="store_true")
    em.add_argument(
        "--no-arm-gravity-compensation",
        action="store_true",
        help="WMM: the arm's motors do not add gravity compensation",
    )
    mode = em.add_mutually_exclusive_group()
    mode.add_argument("--realtime", action="store_true", help="1 kHz with deadlines (default)")
    mode.add_argument("--lockstep", action="store_true", help="wait for each command")
    em.add_argument("--steps", type=int, help="stop after this many commands")
    em.add_argument(
        "--miss-limit", type=int, default=20, help="consecutive misses that trip the reflex (a real FR3: 20)"
    )
    em.add_argument("--log", help="lock-step: save every state to this .npz")
    em.add_argument("--stats", help="save every round-trip / jitter sample to this .npz")
    em.add_argument("--verbose", action="store_true")
    _add_rt(em)
    add_zenoh_arguments(em, hub=True)
    em.set_defaults(func=_emulator)

    ct = sub.add_parser("controller", help="the controller process (RABIC or PD)")
    ct.add_argument("--robot", required=True, help="robot id")
    ct.add_argument("--controller", choices=("rabic", "pd"), default="rabic")
    ct.add_argument("--scenario", help="desired trajectory of this scenario")
    ct.add_argument("--params", help="controller parameter TOML")
    ct.add_argument("--id", help="controller id (default: KIND@ROBOT)")
    ct.add_argument("--steps", type=int, help="stop after this many states")
    ct.add_argument("--meta-timeout", type=float, default=10.0, help="wait this long for the robot [s]")
    ct.add_argument("--log", help="with --steps: save the controller internals to this .npz")
    ct.add_argument(
        "--scenario-start",
        action="store_true",
        help="the robot starts at θd(0): start the reference at θd (scenario runs)",
    )
    ct.add_argument("--verbose", action="store_true")
    _add_rt(ct)
    add_zenoh_arguments(ct)
    ct.set_defaults(func=_controller)

    up = sub.add_parser("up", help="emulator + controller (+ dashboard) as separate processes")
    up.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    up.add_argument("--robot", help="robot id (default: the model name)")
    up.add_argument("--scenario", help="scenario (default: D on the FR3, B.3 on the WMM)")
    up.add_argument("--controller", choices=("rabic", "pd"), default="rabic")
    up.add_argument("--no-dashboard", action="store_true")
    up.add_argument("--port", type=int, default=8080, help="dashboard port")
    up.add_argument("--rt", action="store_true", help="real-time scheduling and CPU affinity")
    up.add_argument("--duration", type=float, help="stop after this many seconds")
    up.add_argument("--record", help="record every message to this MCAP file")
    up.add_argument("--verbose", action="store_true")
    add_zenoh_arguments(up)
    up.set_defaults(func=_up)

    rt = sub.add_parser("router", help="a Zenoh router for multi-host set-ups")
    rt.add_argument("--listen", action="append", default=[], help="endpoint (repeatable)")
    rt.add_argument("--config", help="zenoh json5 configuration (access control, TLS)")
    rt.add_argument("--cfg", action="append", default=[], help="KEY:VALUE (repeatable)")
    rt.add_argument("--verbose", action="store_true")
    rt.set_defaults(func=_router)

    bench = sub.add_parser("bench", help="benchmarks that print figures")
    bs = bench.add_subparsers(dest="bcmd", required=True)
    bc = bs.add_parser("controller", help="µs per control step, RABIC and PD, 7 and 9 joints")
    bc.add_argument("--json", help="write the figures to this file")
    bc.add_argument("--iterations", type=int, default=20000)
    bc.set_defaults(func=_bench_controller)
    bl = bs.add_parser("loop", help="the real closed loop at 1 kHz, separate processes")
    bl.add_argument("--seconds", type=float, default=60.0)
    bl.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    bl.add_argument("--json", help="write the figures to this file")
    bl.add_argument("--rt", action="store_true", help="also ask for real-time scheduling")
    bl.add_argument("--dashboard", action="store_true", help="also run with dashboard + browser")
    bl.add_argument("--cfg", action="append", default=[], help="zenoh KEY:VALUE for both processes")
    bl.add_argument("--verbose", action="store_true")
    bl.set_defaults(func=_bench_loop)
    bk = bs.add_parser("lockstep", help="lock-step steps per second, in-process and over Zenoh")
    bk.add_argument("--json", help="write the figures to this file")
    bk.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run")
    bk.add_argument("--model", choices=("fr3", "wmm"), default="fr3")
    bk.add_argument("--verbose", action="store_true")
    bk.set_defaults(func=_bench_lockstep)
    _add_plugins(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rabic` console script."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    func: Handler = ns.func
    try:
        return func(ns)
    except RabicError as exc:
        print(f"rabic: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
