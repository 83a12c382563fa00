"""Thread-safe ring buffers of time series, filled by Zenoh callbacks and read by the GUI."""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rabic_contract.errors import ParameterError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SeriesSnapshot:
    """A copy of the recent rows of a :class:`SeriesBuffer`.

    Attributes:
        t: row times [s], shape (k,), increasing.
        channels: per channel name, values of shape (k, width).
    """

    t: FloatArray
    channels: dict[str, FloatArray]

    def __len__(self) -> int:
        return int(self.t.shape[0])


class SeriesBuffer:
    """A fixed-capacity ring of rows: one time plus named float channels of fixed width.

    Writers (Zenoh callback threads) call :meth:`append`; the GUI thread calls
    :meth:`snapshot`. Rows must come in time order: a row older than the newest one means
    the source restarted (``restart_scenario`` resets the robot's time), and the buffer
    starts over.
    """

    def __init__(self, capacity: int, widths: Mapping[str, int]) -> None:
        """Create an empty buffer.

        Args:
            capacity: rows kept, > 0 (older rows are overwritten).
            widths: channel name → number of values per row (> 0).

        Raises:
            ParameterError: bad capacity or width.
        """
        if capacity <= 0:
            raise ParameterError("capacity", f"got {capacity}", "an integer > 0")
        for name, width in widths.items():
            if width <= 0:
                raise ParameterError(f"widths[{name!r}]", f"got {width}", "an integer > 0")
        self.capacity = capacity
        self.widths = dict(widths)
        self._t = np.zeros(capacity)
        self._ch = {name: np.zeros((capacity, w)) for name, w in widths.items()}
        self._count = 0  # rows appended since the last clear
        self._lock = threading.Lock()
        self.restarts = 0

    def __len__(self) -> int:
        with self._lock:
            return min(self._count, self.capacity)

    @property
    def last_t(self) -> float:
        """Time of the newest row (``-inf`` when empty)."""
        with self._lock:
            return float(self._t[(self._count - 1) % self.capacity]) if self._count else -math.inf

    def append(self, t: float, rows: Mapping[str, ArrayLike]) -> bool:
        """Add one row.

        Args:
            t: its time [s].
            rows: a value array for every channel, each of its channel's width.

        Returns:
            True if ``t`` was older than the newest row, so the buffer started over.

        Raises:
            ParameterError: a channel is missing or has the wrong width.
        """
        with self._lock:
            restarted = False
            if self._count and t < self._t[(self._count - 1) % self.capacity]:
                self._count = 0
                self.restarts += 1
                restarted = True
            i = self._count % self.capacity
            for name, buf in self._ch.items():
                try:
                    value = rows[name]
                except KeyError:
                    raise ParameterError("rows", f"channel {name!r} missing", f"{sorted(self._ch)}") from None
                row = np.asarray(value, dtype=np.float64).reshape(-1)
                if row.shape[0] != buf.shape[1]:
                    raise ParameterError(f"rows[{name!r}]", f"{row.shape[0]} values", f"{buf.shape[1]}")
                buf[i] = row
            self._t[i] = t
            self._count += 1
            return restarted

    def snapshot(
        self, window_s: float = math.inf, max_points: int | None = None, names: Sequence[str] | None = None
    ) -> SeriesSnapshot:
        """Copy the rows of the last ``window_s`` seconds (relative to the newest row).

        Args:
            window_s: time window [s].
            max_points: decimate by a constant stride to at most this many rows; the
                newest row is always kept.
            names: channels to copy (default: all).

        Returns:
            Rows in time order (copies).
        """
        chosen = list(self._ch) if names is None else list(names)
        with self._lock:
            n = min(self._count, self.capacity)
            if n == 0:
                return SeriesSnapshot(np.zeros(0), {k: np.zeros((0, self._ch[k].shape[1])) for k in chosen})
            start = (self._count - n) % self.capacity
            order = (start + np.arange(n)) % self.capacity
            t = self._t[order]
            first = int(np.searchsorted(t, t[-1] - window_s, side="left")) if math.isfinite(window_s) else 0
            k = n - first
            if max_points is not None and k > max_points:
                stride = math.ceil(k / max_points)
                picked = np.arange(n - 1, first - 1, -stride)[::-1]
            else:
                picked = np.arange(first, n)
            rows = order[picked]
            return SeriesSnapshot(self._t[rows], {name: self._ch[name][rows] for name in chosen})
