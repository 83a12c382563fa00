"""TimePlot's pushes to a real viser server (what the browser receives)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import viser

from dashboard.panels import TimePlot
from tests.integration.conftest import free_port


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield srv
    srv.stop()


def test_subnormals_are_sent_as_zero(server: viser.ViserServer) -> None:
    """A window of ±1e-323 would give uPlot a NaN y range (a chart drawing nothing): those
    values go out as 0; normal values, NaN and the time columns are kept."""
    plot = TimePlot(server.gui, "τ", ("a", "b", "c"), scale=1.0)
    t = np.array([1.0, 1.5, 2.0])
    values = np.array([[1e-323, -5e-324, 2.0], [-1e-320, 1e-300, np.nan], [0.0, -3.0, 3e-308]])
    assert plot.update(t, values)
    x, a, b, c, robot_t = (np.asarray(col) for col in plot.handle.data)
    np.testing.assert_array_equal(x, [-1.0, -0.5, 0.0])
    np.testing.assert_array_equal(robot_t, t)
    np.testing.assert_array_equal(a, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(b, [0.0, 1e-300, -3.0])
    assert c[0] == 2.0 and np.isnan(c[1]) and c[2] == 3e-308
    assert not plot.update(t, values)  # unchanged: nothing sent
