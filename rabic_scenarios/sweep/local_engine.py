"""The embedded engine: a process pool on this machine (spawn: a fresh interpreter per
worker, no MuJoCo state forked from the parent)."""

from __future__ import annotations

import multiprocessing
import signal
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

from rabic_scenarios.sweep.task import RunResult, RunTask, execute


def _ignore_sigint() -> None:
    # Ctrl-C in a terminal reaches the whole process group: the parent decides what stops,
    # a worker finishes the run it has and is then shut down
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _result_of(fut: Future[RunResult], task: RunTask) -> RunResult:
    try:
        return fut.result()
    except Exception as exc:  # a worker that died (BrokenProcessPool) or could not unpickle
        return RunResult(task.run_id, False, None, error=f"{type(exc).__name__}: {exc}")


def run_local(tasks: Sequence[RunTask], workers: int, on_result: Callable[[RunResult], None]) -> None:
    """Run ``tasks`` on ``workers`` processes, calling ``on_result`` as each finishes.

    The first Ctrl-C cancels the runs that have not started and waits for the running ones
    (their results are kept, so ``--resume`` skips them), then raises KeyboardInterrupt; a
    second one abandons them.
    """
    pool = ProcessPoolExecutor(
        max_workers=max(1, workers),
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_ignore_sigint,
    )
    futures = {pool.submit(execute, t): t for t in tasks}
    pending: set[Future[RunResult]] = set(futures)
    try:
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                on_result(_result_of(fut, futures[fut]))
    except KeyboardInterrupt:
        for fut in pending:
            fut.cancel()
        running = [f for f in pending if not f.cancelled()]
        if running:
            print(
                f"\ninterrupted: finishing {len(running)} running run(s) (Ctrl-C again to abandon them)",
                file=sys.stderr,
            )
            try:
                for fut in running:
                    on_result(_result_of(fut, futures[fut]))
            except KeyboardInterrupt:
                for proc in list(getattr(pool, "_processes", {}).values()):  # no public kill
                    proc.kill()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
