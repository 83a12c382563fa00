"""Ring buffers of the dashboard: order, wrap-around, windows, decimation, restarts."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from dashboard.buffers import SeriesBuffer
from rabic_contract.errors import ParameterError


def _fill(buf: SeriesBuffer, n: int, dt: float = 0.02, t0: float = 0.0) -> None:
    for i in range(n):
        buf.append(t0 + i * dt, {"a": (float(i), -float(i)), "b": (float(i) * 10,)})


def test_rows_come_back_in_time_order_after_wrapping() -> None:
    buf = SeriesBuffer(10, {"a": 2, "b": 1})
    _fill(buf, 25)
    snap = buf.snapshot()
    assert len(snap) == 10
    np.testing.assert_allclose(snap.t, np.arange(15, 25) * 0.02)
    np.testing.assert_array_equal(snap.channels["a"][:, 0], np.arange(15, 25))
    np.testing.assert_array_equal(snap.channels["b"][:, 0], np.arange(15, 25) * 10)
    assert buf.last_t == pytest.approx(24 * 0.02)


def test_window_keeps_the_last_seconds_relative_to_the_newest_row() -> None:
    buf = SeriesBuffer(1000, {"a": 2, "b": 1})
    _fill(buf, 500)  # 0 .. 9.98 s
    snap = buf.snapshot(window_s=1.0)
    assert snap.t[-1] == pytest.approx(9.98)
    assert snap.t[0] >= 9.98 - 1.0 - 1e-12
    assert len(snap) == 51


def test_decimation_bounds_the_points_and_keeps_the_newest_row() -> None:
    buf = SeriesBuffer(1000, {"a": 2, "b": 1})
    _fill(buf, 1000)
    snap = buf.snapshot(max_points=300, names=("a",))
    assert len(snap) <= 300
    assert snap.t[-1] == pytest.approx(999 * 0.02)
    assert set(snap.channels) == {"a"}
    assert np.all(np.diff(snap.t) > 0)


def test_snapshot_is_a_copy() -> None:
    buf = SeriesBuffer(5, {"a": 2, "b": 1})
    _fill(buf, 3)
    snap = buf.snapshot()
    snap.channels["a"][:] = 99.0
    assert buf.snapshot().channels["a"][0, 0] == 0.0


def test_time_going_backwards_starts_over() -> None:
    buf = SeriesBuffer(100, {"a": 2, "b": 1})
    _fill(buf, 50, t0=10.0)
    assert buf.append(0.001, {"a": (1.0, 2.0), "b": (3.0,)}) is True
    assert len(buf) == 1
    assert buf.restarts == 1
    assert buf.snapshot().t.tolist() == [0.001]


def test_empty_snapshot_has_the_channel_shapes() -> None:
    buf = SeriesBuffer(4, {"a": 3, "b": 1})
    snap = buf.snapshot(window_s=5.0, max_points=10)
    assert len(snap) == 0
    assert snap.channels["a"].shape == (0, 3)


def test_bad_rows_and_sizes_are_rejected_with_what_is_allowed() -> None:
    with pytest.raises(ParameterError, match="capacity"):
        SeriesBuffer(0, {"a": 1})
    with pytest.raises(ParameterError, match="widths"):
        SeriesBuffer(4, {"a": 0})
    buf = SeriesBuffer(4, {"a": 2})
    with pytest.raises(ParameterError, match="missing"):
        buf.append(0.0, {})
    with pytest.raises(ParameterError, match="values"):
        buf.append(0.0, {"a": (1.0, 2.0, 3.0)})


def test_concurrent_writer_and_reader_see_consistent_rows() -> None:
    buf = SeriesBuffer(256, {"a": 2})
    stop = threading.Event()

    def writer() -> None:
        i = 0
        while not stop.is_set():
            buf.append(i * 1e-3, {"a": (float(i), float(i))})
            i += 1

    th = threading.Thread(target=writer)
    th.start()
    try:
        for _ in range(200):
            snap = buf.snapshot(max_points=50)
            a = snap.channels["a"]
            np.testing.assert_array_equal(a[:, 0], a[:, 1])  # never a half-written row
            np.testing.assert_allclose(a[:, 0] * 1e-3, snap.t)
            assert np.all(np.diff(snap.t) > 0)
    finally:
        stop.set()
        th.join()
