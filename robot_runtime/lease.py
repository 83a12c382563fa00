"""Single writer: the robot accepts commands from one controller at a time."""

from __future__ import annotations

import threading
import time

DEFAULT_LEASE_TIMEOUT_NS = 1_000_000_000
"""A lease lapses after this long without a command from its holder [ns]."""

RELEASE_GRACE_NS = 100_000_000
"""For this long after a release, commands of the controller that released are late ones
still in flight (it answers states until its release is acknowledged) [ns]."""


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
        self._released_by = ""
        self._released_ns = 0

    def claim(self, sender: str, now_ns: int | None = None) -> tuple[bool, str]:
        """Try to claim for ``sender``; returns ``(ok, holder after the call)``."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        with self._lock:
            if self.holder and self.holder != sender and now - self._last_ns < self.timeout_ns:
                return False, self.holder
            self.holder = sender
            self._last_ns = now
            return True, sender

    def release(self, sender: str, now_ns: int | None = None) -> bool:
        """Release if ``sender`` holds the lease."""
        with self._lock:
            if self.holder != sender:
                return False
            self.holder = ""
            self._released_by = sender
            self._released_ns = time.monotonic_ns() if now_ns is None else now_ns
            return True

    def just_released(self, sender: str, now_ns: int) -> bool:
        """Whether ``sender`` released the lease less than :data:`RELEASE_GRACE_NS` ago (its
        command is a late one, not an intruder's)."""
        return sender == self._released_by and now_ns - self._released_ns < RELEASE_GRACE_NS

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
