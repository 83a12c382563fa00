"""Rate-limited logging: bad input is logged, but never once per tick."""

from __future__ import annotations

import logging
import time


class RateLimitedLog:
    """Logs at most one line per ``period_s`` per key; counts what it suppressed."""

    def __init__(self, logger: logging.Logger, period_s: float = 1.0) -> None:
        self.logger = logger
        self.period_ns = int(period_s * 1e9)
        self._last: dict[str, int] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, key: str, msg: str, *args: object) -> None:
        """Log ``msg`` unless ``key`` was logged less than a period ago."""
        now = time.monotonic_ns()
        last = self._last.get(key)
        if last is not None and now - last < self.period_ns:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._last[key] = now
        skipped = self._suppressed.pop(key, 0)
        suffix = f" ({skipped} more suppressed)" if skipped else ""
        self.logger.warning(msg + suffix, *args)
