"""Print a robot's health as a client sees it: one hex-encoded payload per line.

    python -m tests.integration.health_probe ROBOT SECONDS [zenoh options]

For processes in another network namespace (``ip netns exec NS ...``), where the test
process cannot open a session itself. Prints ``probe ready`` once subscribed; exits after
SECONDS or on SIGTERM, closing its session.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

import zenoh

from rabic_contract.keys import RobotKeys
from rabic_contract.zenoh_config import add_zenoh_arguments, open_session, options_from_args


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="health_probe")
    parser.add_argument("robot", help="robot id")
    parser.add_argument("seconds", type=float, help="exit after this long [s]")
    add_zenoh_arguments(parser)
    ns = parser.parse_args(argv)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda signum, frame: done.set())
    lock = threading.Lock()

    def on_health(sample: zenoh.Sample) -> None:
        with lock:
            print(sample.payload.to_bytes().hex(), flush=True)

    with (
        open_session(options_from_args(ns)) as session,
        session.declare_subscriber(RobotKeys.for_robot(ns.robot).health, on_health),
    ):
        print("probe ready", flush=True)
        done.wait(ns.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
