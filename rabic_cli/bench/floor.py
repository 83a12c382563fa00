"""The floor of the 1 kHz loop: a bare paced Zenoh ping-pong with the loop's session
settings, payload sizes, publisher QoS, waiting pattern and real-time settings, but no
codec, no control law and no physics.

``robot`` publishes a state-sized payload on an absolute 1 ms grid (the emulator's
:func:`~rabic_contract.clock.wait_until`) and waits on an event set by its command
callback (``Callback(indirect=False)``, as :mod:`robot_runtime.endpoint`); ``controller``
answers a command-sized payload from its state callback (as the controller node). The
round trip is measured like the robot's deadline monitor: state put → matching command in
the callback. What the real loop costs above this is the project's own work.

``python -m rabic_cli.bench.floor robot|controller --hub HUB ...`` are the two roles;
:func:`measure_floor` runs both as child processes.
"""

from __future__ import annotations

import argparse
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from rabic_contract.clock import summarize_us, wait_until
from rabic_contract.proc import Child, exit_process, stop_all
from rabic_contract.rt import RealtimeConfig, RealtimeScope, parse_cpus

STATE_KEY = "rabic/floor/state"
COMMAND_KEY = "rabic/floor/command"
SEQ = struct.Struct("<Q")


def _session(hub: str, listen: bool) -> Any:
    from rabic_contract.zenoh_config import ZenohOptions, open_session

    return open_session(ZenohOptions(hub=listen, hub_endpoint=hub))


def _publisher(session: Any, key: str) -> Any:
    import zenoh

    return session.declare_publisher(
        key, express=True, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.REAL_TIME
    )


def robot(hub: str, seconds: float, payload_bytes: int, out: Path, rt: RealtimeConfig) -> int:
    """The robot side: ``seconds`` of paced states; writes the round trips [µs] to ``out``."""
    import zenoh

    from rabic_contract.zenoh_config import wait_matched

    n = int(seconds * 1000)
    rtt = np.zeros(n)
    got = 0
    lock = threading.Lock()
    answered = threading.Event()
    pending = [-1, 0]  # seq awaited, its send time [ns]
    arrival = [0]

    def on_command(sample: zenoh.Sample) -> None:
        t = time.monotonic_ns()
        seq = SEQ.unpack_from(sample.payload.to_bytes())[0]
        with lock:
            if seq == pending[0]:
                arrival[0] = t
                answered.set()

    payload = bytearray(payload_bytes)
    with _session(hub, listen=True) as s:
        pub = _publisher(s, STATE_KEY)
        sub = s.declare_subscriber(COMMAND_KEY, zenoh.handlers.Callback(on_command, indirect=False))
        with RealtimeScope(rt, "floor robot"):
            wait_matched(pub, 30.0)  # the controller subscribed
            t_next = time.monotonic_ns() + 200_000_000
            for k in range(n):
                wait_until(t_next, 100_000)
                SEQ.pack_into(payload, 0, k)
                with lock:
                    pending[0] = k
                    answered.clear()
                t_send = time.monotonic_ns()
                pub.put(bytes(payload))
                if answered.wait(max(0.0, (t_next + 900_000 - time.monotonic_ns()) * 1e-9)):
                    rtt[got] = (arrival[0] - t_send) * 1e-3
                    got += 1
                t_next += 1_000_000
        sub.undeclare()
        pub.undeclare()
    np.save(out, rtt[:got])
    return 0


def controller(hub: str, seconds: float, reply_bytes: int, rt: RealtimeConfig) -> int:
    """The controller side: answers every state until ``seconds`` + start-up have passed."""
    import zenoh

    reply = bytearray(reply_bytes)
    with _session(hub, listen=False) as s:
        pub = _publisher(s, COMMAND_KEY)

        def on_state(sample: zenoh.Sample) -> None:
            reply[:8] = sample.payload.to_bytes()[:8]
            pub.put(bytes(reply))

        sub = s.declare_subscriber(STATE_KEY, zenoh.handlers.Callback(on_state, indirect=False))
        with RealtimeScope(rt, "floor controller"):
            time.sleep(seconds + 35.0)  # stopped by the parent when the robot is done
        sub.undeclare()
        pub.undeclare()
    return 0


def measure_floor(
    seconds: float,
    state_bytes: int,
    command_bytes: int,
    workdir: Path,
    *,
    rt: bool = True,
    hub: str | None = None,
) -> dict[str, Any]:
    """Both roles as child processes, the robot pinned as the emulator (CPU 1) and the
    controller as the controller (CPU 0) when ``rt``, meeting at ``hub`` (default: a free
    TCP loopback port); returns the round-trip percentiles."""
    from rabic_cli.bench.results import bench_hub  # (not at the top: the children import this module)

    hub = hub or bench_hub("tcp", workdir)
    out = workdir / "floor_rtt.npy"
    base = [sys.executable, "-m", "rabic_cli.bench.floor"]
    rt_r = ["--cpus", "1"] if rt else ["--no-rt"]
    rt_c = ["--cpus", "0"] if rt else ["--no-rt"]
    robot_p = Child(
        "floor-robot",
        [
            *base,
            "robot",
            "--hub",
            hub,
            "--seconds",
            str(seconds),
            "--bytes",
            str(state_bytes),
            "--out",
            str(out),
            *rt_r,
        ],
        workdir / "floor-robot.log",
    )
    ctl_p = Child(
        "floor-controller",
        [*base, "controller", "--hub", hub, "--seconds", str(seconds), "--bytes", str(command_bytes), *rt_c],
        workdir / "floor-controller.log",
    )
    try:
        robot_p.start()
        ctl_p.start()
        if robot_p.wait(seconds + 60.0) != 0:
            raise RuntimeError(f"floor robot failed:\n{robot_p.output()[-2000:]}")
    finally:
        stop_all([robot_p, ctl_p])
    return summarize_us(np.load(out)).as_dict()


def main(argv: list[str] | None = None) -> int:
    """``python -m rabic_cli.bench.floor robot|controller --hub HUB --seconds S --bytes N``."""
    p = argparse.ArgumentParser(prog="python -m rabic_cli.bench.floor")
    p.add_argument("role", choices=("robot", "controller"))
    p.add_argument("--hub", required=True)
    p.add_argument("--seconds", type=float, required=True)
    p.add_argument("--bytes", type=int, required=True, help="payload size")
    p.add_argument("--out", help="robot: where to save the round trips (.npy)")
    p.add_argument("--no-rt", dest="rt", action="store_false")
    p.add_argument("--cpus")
    ns = p.parse_args(argv)
    rt = RealtimeConfig(enabled=ns.rt, cpus=parse_cpus(ns.cpus))
    if ns.role == "robot":
        return robot(ns.hub, ns.seconds, ns.bytes, Path(ns.out), rt)
    return controller(ns.hub, ns.seconds, ns.bytes, rt)


if __name__ == "__main__":
    exit_process(main())  # a Zenoh process: no interpreter teardown (see exit_process)
