"""`rabic bench controller`: µs per control step for RABIC and PD at 7 and 9 joints.

``--idle-gap-us G`` sleeps G µs before each timed step: in the 1 kHz loop a step follows ~1 ms
in which the CPU ran Zenoh, the kernel and nothing of the controller's, so it meets cold
caches; back to back (G = 0) it runs hot. The loop's figure lies near the gap's."""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np

from controller_service.base import make_controller
from controller_service.params import load_shipped
from controller_service.trajectories import paper_fr3_trajectory, paper_wmm_trajectory
from rabic_cli.bench.results import write_json
from rabic_contract.errors import ParameterError

SETS = {
    ("rabic", 7): ("paper_fr3_rabic", paper_fr3_trajectory),
    ("rabic", 9): ("paper_wmm_rabic", paper_wmm_trajectory),
    ("pd", 7): ("paper_fr3_pd", paper_fr3_trajectory),
    ("pd", 9): ("paper_wmm_pd", paper_wmm_trajectory),
}


def time_controller(
    params_name: str, traj_factory: object, iterations: int, idle_gap_s: float = 0.0
) -> np.ndarray:
    """Per-call times [µs] of ``compute`` on a slowly varying synthetic state, each call
    after a sleep of ``idle_gap_s`` (0: back to back)."""
    params = load_shipped(params_name)
    traj = traj_factory()  # type: ignore[operator]
    ctrl = make_controller(params, traj, 1e-3)
    n = params.dof
    rng = np.random.default_rng(0)
    ev = traj.evaluator()
    ev.evaluate(0.0)
    q = ev.q + rng.normal(0.0, 0.01, n)
    dq = ev.dq.copy()
    tau_ext = np.zeros(n)
    ctrl.reset(0.0, q, dq)
    out = np.empty(iterations)
    gc.disable()
    try:
        for k in range(iterations):
            t = k * 1e-3
            q += 1e-3 * dq
            if idle_gap_s:
                time.sleep(idle_gap_s)
            t0 = time.perf_counter_ns()
            ctrl.compute(t, q, dq, tau_ext)
            out[k] = (time.perf_counter_ns() - t0) * 1e-3
    finally:
        gc.enable()
    return out[iterations // 10 :]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `rabic bench controller`."""
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--iterations", type=int, default=20000)
    parser.add_argument(
        "--idle-gap-us",
        type=float,
        default=0.0,
        help="sleep this long before each step (the loop's cold caches; default 0: back to back)",
    )


def run(ns: argparse.Namespace) -> int:
    """Entry point of `rabic bench controller`."""
    if not ns.idle_gap_us >= 0:
        raise ParameterError("--idle-gap-us", f"got {ns.idle_gap_us}", ">= 0 [µs]")
    return bench(ns.json, ns.iterations, ns.idle_gap_us * 1e-6)


def bench(json_path: str | None, iterations: int, idle_gap_s: float = 0.0) -> int:
    """Print (and optionally write) median and p99 per controller and joint count."""
    result: dict[str, dict[str, dict[str, float]]] = {"rabic": {}, "pd": {}}
    print(f"{'controller':10s} {'dof':>3s} {'median µs':>10s} {'p99 µs':>9s}")
    for (kind, dof), (name, factory) in SETS.items():
        ts = time_controller(name, factory, iterations, idle_gap_s)
        med, p99 = float(np.median(ts)), float(np.percentile(ts, 99))
        result[kind][str(dof)] = {"median_us": round(med, 2), "p99_us": round(p99, 2)}
        print(f"{kind:10s} {dof:3d} {med:10.2f} {p99:9.2f}")
    if json_path:
        write_json(result, json_path, echo=False)  # the table above is the printout
    return 0
