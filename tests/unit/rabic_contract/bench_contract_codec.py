"""Micro-benchmark of the wire codec: prints median µs per call (not a test).

Run: ``.venv/bin/python tests/unit/rabic_contract/bench_contract_codec.py [--dof 7]``

Each figure is the median over batches of the per-call time of a batch of calls.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from contract_samples import sample_messages, sample_state

from rabic_contract import codec
from rabic_contract.messages import CommandMsg, StateMsg, TelemetryMsg


def median_us(fn: Callable[[], object], batches: int = 200, per_batch: int = 100) -> tuple[float, float]:
    for _ in range(per_batch):  # warm-up
        fn()
    samples = []
    for _ in range(batches):
        t0 = time.perf_counter_ns()
        for _ in range(per_batch):
            fn()
        samples.append((time.perf_counter_ns() - t0) / per_batch / 1e3)
    return statistics.median(samples), min(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--dof", type=int, default=7)
    parser.add_argument("--gc", action="store_true", help="leave the garbage collector on")
    args = parser.parse_args()
    n = args.dof
    if not args.gc:
        gc.disable()

    state = sample_state(n)
    state_enc = codec.StateEncoder("fr3", n)
    state_bytes = state_enc.encode(state, 1)
    tau = np.linspace(-1.0, 1.0, n)
    cmd_enc = codec.CommandEncoder("ctl", n)
    cmd_bytes = cmd_enc.encode(tau, 1, 1)
    msgs = sample_messages(n)
    telemetry = msgs["telemetry"]
    assert isinstance(telemetry, TelemetryMsg)
    tel_bytes = codec.encode_telemetry(telemetry)

    rows: list[tuple[str, Callable[[], object]]] = [
        ("state   encode (StateEncoder)", lambda: state_enc.encode(state, 1)),
        ("state   encode (encode_state)", lambda: codec.encode_state(StateMsg("fr3", 1, 0, state))),
        ("state   decode", lambda: codec.decode_state(state_bytes, n)),
        ("state   encode+decode", lambda: codec.decode_state(state_enc.encode(state, 1), n)),
        ("command encode (CommandEncoder)", lambda: cmd_enc.encode(tau, 1, 1)),
        (
            "command encode (encode_command)",
            lambda: codec.encode_command(CommandMsg("ctl", 1, 0, 1, tau)),
        ),
        ("command decode", lambda: codec.decode_command(cmd_bytes, n)),
        ("command encode+decode", lambda: codec.decode_command(cmd_enc.encode(tau, 1, 1), n)),
        (
            "telemetry encode+decode",
            lambda: codec.decode_telemetry(codec.encode_telemetry(telemetry), n),
        ),
    ]
    print(f"dof={n}: state {len(state_bytes)} B, command {len(cmd_bytes)} B, telemetry {len(tel_bytes)} B")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, gc {'on' if args.gc else 'off'}")
    print(f"{'':34s} {'median':>9s} {'min':>9s}  (µs per call, batches of 100)")
    for name, fn in rows:
        med, best = median_us(fn)
        print(f"{name:34s} {med:9.2f} {best:9.2f}")


if __name__ == "__main__":
    main()
