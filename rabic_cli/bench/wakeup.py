"""`rabic bench wakeup`: how late a real-time thread wakes when other work shares its CPU.

A loop thread at ``SCHED_FIFO`` takes its CPU from any normal-priority task that runs in
user space at once. From a task running kernel code it takes the CPU only where the kernel
lets it: anywhere under the ``full`` and ``rt`` preemption models, only at preemption
points or the return to user space under ``none`` and ``voluntary``
(:func:`rabic_contract.rt.kernel_preemption`). This benchmark measures what that costs a
1 kHz loop on this machine: a process pinned to one CPU at ``SCHED_FIFO`` sleeps to each
tick of an absolute 1 ms grid and records how late it woke, first with nothing else pinned
there (``idle``), then with one normal-priority process on the same CPU doing each kind of
work:

- ``spin``: a busy loop in user space (what priority alone handles);
- ``write``: 8 MiB written to a file over and over (the page-cache copy: a recorder);
- ``mmap``: 64 MiB mapped, touched and unmapped over and over (page faults and unmapping:
  a browser, an allocator returning memory).

Measured on this project's 2-core VM (``preempt=none``, 2026-12-25 05:48–05:54, 10 s each,
2–4 runs; p99.9 / max): idle 78–477 µs / 0.13–2.2 ms (the host); spin 30–42 µs / 0.07–0.43 ms;
write 614–1257 µs / 0.68–2.2 ms, with 1–6.7 % of the wake-ups over 500 µs in every run;
mmap 79–106 µs / 0.23 ms in two runs, 6.1 / 11.3 ms in a first one. A 900 µs deadline
survives user-space work beside the loop and not kernel work: on such a kernel the loops'
CPUs must not host the helpers' kernel work, however low their priority.

``python -m rabic_cli.bench.wakeup waker CPU SECONDS`` is the measuring process (JSON on
stdout), ``… load KIND CPU DIR`` one load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rabic_contract.errors import ParameterError

LOADS = ("spin", "write", "mmap")
WRITE_BYTES = 8 << 20
MMAP_BYTES = 64 << 20
WAKER_PRIORITY = 60
"""Above the loops' 50 (so a loop left running elsewhere does not count), below the
kernel's own real-time threads."""
LOAD_START_S = 0.3
"""Time a load gets to start before the waker measures [s]."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic bench wakeup`."""
    parser.add_argument("--seconds", type=float, default=10.0, help="per load [s] (default: 10)")
    parser.add_argument(
        "--cpu", type=int, help="the CPU to measure (default: the highest allowed, the emulator's)"
    )
    parser.add_argument(
        "--loads",
        default=",".join(LOADS),
        help=f"comma-separated loads after idle (default: {','.join(LOADS)})",
    )
    parser.add_argument("--json", help="also write the figures to this file")


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic bench wakeup`."""
    from rabic_cli.bench.results import write_json
    from rabic_contract.rt import kernel_preemption

    loads = [x.strip() for x in ns.loads.split(",") if x.strip()]
    bad = [x for x in loads if x not in LOADS]
    if bad:
        raise ParameterError("--loads", f"has {', '.join(bad)}", f"any of {', '.join(LOADS)}")
    if not ns.seconds > 0:
        raise ParameterError("--seconds", f"is {ns.seconds}", "> 0")
    allowed = os.sched_getaffinity(0)
    cpu = max(allowed) if ns.cpu is None else ns.cpu
    if cpu not in allowed:
        raise ParameterError("--cpu", f"is {cpu}", f"one of the allowed CPUs {sorted(allowed)}")
    result: dict[str, Any] = {"cpu": cpu, "seconds": ns.seconds, "kernel_preemption": kernel_preemption()}
    with tempfile.TemporaryDirectory(prefix="rabic-wakeup-") as tmp:
        for kind in ("idle", *loads):
            result[kind] = measure(kind, cpu, ns.seconds, Path(tmp))
            r = result[kind]
            print(
                f"{kind:5s} wake-up lateness µs: p50 {r['p50_us']:.0f}, p99 {r['p99_us']:.0f}, "
                f"p99.9 {r['p999_us']:.0f}, max {r['max_us']:.0f}; over 500 µs {r['over_500us']} of "
                f"{r['wakeups']}{'' if r['rt'] else ' (SCHED_FIFO refused: normal priority)'}",
                file=sys.stderr,
                flush=True,
            )
    write_json(result, ns.json)
    return 0


def measure(kind: str, cpu: int, seconds: float, workdir: Path) -> dict[str, Any]:
    """The waker's figures with load ``kind`` (``idle``: none) on ``cpu``."""
    load = None
    if kind != "idle":
        load = subprocess.Popen([sys.executable, "-m", __name__, "load", kind, str(cpu), str(workdir)])
        time.sleep(LOAD_START_S)  # its imports and first pass; the waker's own start-up covers the rest
    try:
        out = subprocess.run(
            [sys.executable, "-m", __name__, "waker", str(cpu), str(seconds)],
            capture_output=True,
            text=True,
            timeout=seconds + 60,
            check=True,
        )
    finally:
        if load is not None:
            load.kill()
            load.wait()
    figures: dict[str, Any] = json.loads(out.stdout)
    return figures


def _waker(cpu: int, seconds: float) -> dict[str, Any]:
    import numpy as np

    from rabic_contract.rt import lower_timer_slack

    os.sched_setaffinity(0, {cpu})
    lower_timer_slack()
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(WAKER_PRIORITY))
        rt = True
    except (OSError, AttributeError):
        rt = False
    n = max(1, int(seconds * 1000))
    late = np.zeros(n, np.int64)
    t = time.monotonic_ns() + 1_000_000
    for i in range(n):
        while (d := t - time.monotonic_ns()) > 0:
            time.sleep(d * 1e-9)
        late[i] = time.monotonic_ns() - t
        t += 1_000_000
    us = late * 1e-3
    p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
    return {
        "wakeups": n,
        "p50_us": round(float(p50), 1),
        "p99_us": round(float(p99), 1),
        "p999_us": round(float(p999), 1),
        "max_us": round(float(us.max()), 1),
        "over_200us": int(np.count_nonzero(us > 200)),
        "over_500us": int(np.count_nonzero(us > 500)),
        "rt": rt,
    }


def _load(kind: str, cpu: int, workdir: Path) -> None:
    import mmap

    os.sched_setaffinity(0, {cpu})
    if kind == "spin":
        while True:
            pass
    if kind == "write":
        block = b"w" * WRITE_BYTES
        path = workdir / f"write-{os.getpid()}.bin"
        while True:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.write(fd, block)
            os.close(fd)
    while True:  # a fresh buffer each time, as Python allocates a large bytes object: mapped by
        m = mmap.mmap(-1, MMAP_BYTES)  # glibc, faulted in page by page, unmapped when freed
        m.write(b"m" * MMAP_BYTES)
        m.close()


def main(argv: list[str] | None = None) -> int:
    """``waker CPU SECONDS`` or ``load KIND CPU DIR``."""
    p = argparse.ArgumentParser(prog="python -m rabic_cli.bench.wakeup")
    sub = p.add_subparsers(dest="role", required=True)
    w = sub.add_parser("waker")
    w.add_argument("cpu", type=int)
    w.add_argument("seconds", type=float)
    ld = sub.add_parser("load")
    ld.add_argument("kind", choices=LOADS)
    ld.add_argument("cpu", type=int)
    ld.add_argument("dir", type=Path)
    ns = p.parse_args(argv)
    if ns.role == "waker":
        print(json.dumps(_waker(ns.cpu, ns.seconds)))
    else:
        _load(ns.kind, ns.cpu, ns.dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
