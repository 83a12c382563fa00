"""The cluster engine: one Ray task per run (one CPU each), results streamed back as they
finish (``ray.wait``), a run whose worker process or node died retried by Ray
(``max_retries``). Ray is optional: ``pip install 'rabic-hil[cluster]'``.

A task writes its outputs in a temporary directory on its node and returns them (the
metrics and, unless ``--metrics-only``, the plots and the MCAP log); the driver writes
them under ``DIR/runs/<id>/``: nothing needs a shared file system.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from rabic_contract.errors import RabicError
from rabic_scenarios.sweep.task import RunResult, RunTask, execute

MAX_RETRIES = 3
"""Retries of a run whose worker died (system failures; a run that raises is not retried:
the runs are deterministic, it would raise again)."""


class EngineUnavailable(RabicError, RuntimeError):
    """The engine's package is not installed, or its cluster cannot be reached."""


LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Set to 0, Ray's address detection gives loopback (as on a laptop) instead of this machine's
LAN address: a local instance then advertises and connects on 127.0.0.1 only."""


def import_ray(local: bool) -> Any:
    """Ray, imported (``local``: for an instance on this machine, on loopback).

    Raises:
        EngineUnavailable: it is not installed.
    """
    if local:
        os.environ.setdefault(LOOPBACK_ENV, "0")  # read once, when Ray is imported
    try:
        import ray
    except ImportError:
        raise EngineUnavailable(
            "the ray engine needs Ray: pip install 'rabic-hil[cluster]' (or use --engine local)"
        ) from None
    return ray


def run_ray(
    tasks: Sequence[RunTask],
    address: str | None,
    workers: int,
    on_result: Callable[[RunResult], None],
) -> None:
    """Run ``tasks`` on a Ray cluster, calling ``on_result`` as each finishes.

    Args:
        tasks: the runs (their ``run_dir`` should be None: the files come back).
        address: ``auto`` (the cluster this machine belongs to), ``HOST:PORT`` (its GCS),
            ``ray://HOST:PORT`` (Ray Client); None: start a Ray instance on this machine,
            on loopback, with ``workers`` CPUs.
        workers: CPUs of the local instance (ignored with an address).
        on_result: called in the driver for every finished or failed run.

    Raises:
        EngineUnavailable: Ray is not installed.
        KeyboardInterrupt: after cancelling the runs left (Ctrl-C).
    """
    ray = import_ray(local=not address)
    # every node runs the rabic-hil installed there (docs/sweeps.md); a local instance's
    # workers inherit this process's environment (PYTHONPATH of a checkout included)
    common: dict[str, Any] = {"log_to_driver": False}
    if address:
        try:
            ray.init(address=address, **common)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise EngineUnavailable(f"no Ray cluster at {address!r}: {exc}") from None
    else:
        ray.init(
            num_cpus=max(1, workers),
            include_dashboard=False,
            _node_ip_address="127.0.0.1",
            **common,
        )
    try:
        remote = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(execute)
        refs = {remote.remote(t): t for t in tasks}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    task = refs[ref]
                    try:
                        result = ray.get(ref)
                    except Exception as exc:  # retries exhausted, node lost, ...
                        result = RunResult(task.run_id, False, None, error=f"{type(exc).__name__}: {exc}")
                    on_result(result)
        except KeyboardInterrupt:
            print(f"\ninterrupted: cancelling {len(pending)} run(s)", file=sys.stderr)
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        ray.shutdown()
