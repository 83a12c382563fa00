"""Start franky-sim (a libfranka-protocol MuJoCo FR3) for the bridge, at a chosen pose.

``python -m franka_bridge.sim [--hostname auto|ADDRESS] [--q0 Q1,...,Q7]``

franky-sim listens on TCP port 1337 (robot) and 1338 (gripper) of one address, as a real
FR3 does; libfranka cannot be pointed at another port. Several simulators on one machine
therefore take different loopback addresses (127.x.y.z): ``--hostname auto`` picks a free
one at random, so concurrent test runs do not collide. The chosen address is printed as
``franky-sim ready at ADDRESS``; the bridge then takes ``--robot-ip ADDRESS``.

The default pose is θd(0) of the paper's Scenario C/D trajectory. Needs the ``franky-sim``
package (a test extra); this module is not imported by the bridge itself.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import socket
import sys
from collections.abc import Iterator
from types import FrameType

SCENARIO_D_Q0_rad: tuple[float, ...] = (0.0, 0.38, 1.01, -2.3, -0.51, 2.45, 1.17)
FRANKA_PORTS = (1337, 1338)


def _free(address: str) -> bool:
    for port in FRANKA_PORTS:
        with socket.socket() as s:
            try:
                s.bind((address, port))
            except OSError:
                return False
    return True


def random_loopback_addresses(seed: int | None = None) -> Iterator[str]:
    """Endless random 127.a.b.c addresses (not .0 / .255 hosts) whose ports 1337 and 1338
    are free now."""
    rng = random.Random(seed if seed is not None else os.getpid() ^ int.from_bytes(os.urandom(4), "little"))
    while True:
        address = f"127.{rng.randint(1, 254)}.{rng.randint(0, 255)}.{rng.randint(1, 254)}"
        if _free(address):
            yield address


def main(argv: list[str] | None = None) -> int:
    """Run franky-sim until SIGINT/SIGTERM."""
    p = argparse.ArgumentParser(prog="python -m franka_bridge.sim", description=__doc__.split("\n\n")[0])
    p.add_argument("--hostname", default="auto", help="address to bind, or auto (a free 127.x.y.z)")
    p.add_argument(
        "--q0",
        default=",".join(str(v) for v in SCENARIO_D_Q0_rad),
        help="initial joint positions [rad], 7 comma-separated values (default: Scenario D θd(0))",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="fraction of real time to run at (default 1; 0.5: one 1 ms step every 2 ms, which "
        "halves franky-sim's CPU use on a busy machine - its clock still advances 1 ms a state)",
    )
    ns = p.parse_args(argv)
    if not (0.01 <= ns.speed <= 1.0):
        p.error(f"--speed must be in [0.01, 1], got {ns.speed}")
    q0 = tuple(float(v) for v in ns.q0.split(","))
    if len(q0) != 7:
        p.error(f"--q0 needs 7 values, got {len(q0)}")
    try:
        from franky_sim import SimulationServer
        from franky_sim.mujoco_simulator import MujocoSimulator
    except ImportError as exc:
        print(f"franky-sim is not installed ({exc}): pip install franky-sim", file=sys.stderr)
        return 2
    candidates = random_loopback_addresses() if ns.hostname == "auto" else iter([ns.hostname])
    with MujocoSimulator(enable_visualization=False) as sim:
        robot = sim.add_robot(initial_q=q0)
        with SimulationServer(sim, hostname_candidates=candidates) as server:

            def on_signal(signum: int, frame: FrameType | None) -> None:
                del signum, frame
                server.running = False

            signal.signal(signal.SIGTERM, on_signal)
            signal.signal(signal.SIGINT, on_signal)
            print(f"franky-sim ready at {robot.hostname}", flush=True)
            server.run_forever(realtime=1.0 / ns.speed)
    print("franky-sim stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
