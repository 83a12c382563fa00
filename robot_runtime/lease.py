"""Single writer: the robot accepts commands from one controller at a time."""

from __future__ import annotations

import threading
import time

DEFAULT_LEASE_TIMEOUT_NS = 1_000_000_000
"""A lease lapses after this long without a command from its holder [ns]."""


class CommandLease:
    """Who may command the robot. Thread-safe (claimed from the control callback).

    A controller claims the lease on the ``control`` key before commanding; a claim by
    another controller is refused while the lease is held and active. The lease is
    released explicitly, or lapses when its holder has sent nothing for ``timeout_ns``.
    """

    def __init__(self, timeout_ns: int = DEFAULT_LEASE_TIMEOUT_NS) -> None:
        self.timeout_ns = timeout_ns
        self._lock = threading.Lock()
        self.holder = ""
        self._last_ns = 0

    def claim(self, sender: str, now_ns: int | None = None) -> tuple[bool, str]:
        """Try to claim for ``sender``; returns ``(ok, holder after the call)``."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        with self._lock:
            if self.holder and self.holder != sender and now - self._last_ns < self.timeout_ns:
                return False, self.holder
            self.holder = sender
            self._last_ns = now
            return True, sender

    def release(self, sender: str) -> bool:
        """Release if ``sender`` holds the lease."""
        with self._lock:
            if self.holder != sender:
                return False
            self.holder = ""
            return True

    def accepts(self, sender: str, now_ns: int) -> bool:
        """Whether a command from ``sender`` may be applied (and refresh the lease)."""
        if sender != self.holder:
            return False
        self._last_ns = now_ns
        return True

    def expire(self, now_ns: int) -> str:
        """Drop a lapsed lease; returns the id that lost it (``""`` if none)."""
        with self._lock:
            if self.holder and now_ns - self._last_ns >= self.timeout_ns:
                lost, self.holder = self.holder, ""
                return lost
        return ""
