"""Process plumbing shared by the services: run a loop in a thread until a signal."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any


def run_until_signal(target: Callable[[], Any], stop: Callable[[], None], *, name: str = "loop") -> Any:
    """Run ``target`` in a thread; on SIGINT/SIGTERM call ``stop`` and wait for it.

    The main thread only waits (so Python signal handlers run even while ``target`` is
    blocked in native code). Returns what ``target`` returned; re-raises its exception.
    """
    result: dict[str, Any] = {}

    def body() -> None:
        try:
            result["value"] = target()
        except BaseException as exc:
            result["error"] = exc

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del frame
        result.setdefault("signal", signum)
        stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    thread = threading.Thread(target=body, name=name, daemon=True)
    thread.start()
    try:
        while thread.is_alive():
            thread.join(timeout=0.2)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    if "error" in result:
        raise result["error"]
    return result.get("value")
