"""A raw-UDP Python ping-pong with the loop's payload sizes and 1 kHz pacing: the baseline
the Zenoh round trip is compared with."""

from __future__ import annotations

import argparse
import socket
import sys
import time

import numpy as np

from rabic_contract.clock import wait_until


def echo(port: int, reply_bytes: int, idle_timeout_s: float) -> None:
    """Answer every datagram with ``reply_bytes`` bytes until idle for ``idle_timeout_s``."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        s.settimeout(idle_timeout_s)
        reply = bytes(reply_bytes)
        try:
            while True:
                data, addr = s.recvfrom(65536)
                if data == b"stop":
                    return
                s.sendto(data[:8] + reply[8:], addr)
        except TimeoutError:
            return


def ping(port: int, request_bytes: int, seconds: float, period_ns: int = 1_000_000) -> np.ndarray:
    """Paced ping-pong; returns round trips [µs] (lost replies are skipped)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(0.0009)
        payload = bytearray(request_bytes)
        n = int(seconds * 1e9 / period_ns)
        out = np.zeros(n)
        got = 0
        t_next = time.monotonic_ns() + period_ns
        for k in range(n):
            wait_until(t_next, 100_000)
            t_next += period_ns
            payload[:8] = k.to_bytes(8, "little")
            t0 = time.monotonic_ns()
            s.sendto(payload, ("127.0.0.1", port))
            try:
                while True:
                    data = s.recv(65536)
                    if data[:8] == payload[:8]:
                        out[got] = (time.monotonic_ns() - t0) * 1e-3
                        got += 1
                        break
            except TimeoutError:
                continue
        s.sendto(b"stop", ("127.0.0.1", port))
        return out[:got]


def main(argv: list[str] | None = None) -> int:
    """``python -m rabic_cli.bench.udp echo PORT REPLY_BYTES``."""
    p = argparse.ArgumentParser()
    p.add_argument("role", choices=("echo",))
    p.add_argument("port", type=int)
    p.add_argument("reply_bytes", type=int)
    p.add_argument("--idle-timeout", type=float, default=30.0)
    ns = p.parse_args(argv)
    echo(ns.port, ns.reply_bytes, ns.idle_timeout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
