"""The libfranka-like torque checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rabic_contract.errors import ParameterError
from robot_emulator.torque_limits import TorqueLimiter


def _limiter(rate: float = 1000.0) -> TorqueLimiter:
    return TorqueLimiter(np.array([87.0, 12.0]), np.array([rate, rate]), 0.001)


def test_clips_magnitude_and_flags() -> None:
    lim = _limiter(math.inf)
    out = np.zeros(2)
    assert lim.apply(np.array([100.0, -20.0]), out)
    np.testing.assert_array_equal(out, [87.0, -12.0])
    assert not lim.apply(np.array([10.0, -2.0]), out)
    np.testing.assert_array_equal(out, [10.0, -2.0])


def test_rate_limit_is_relative_to_last_applied() -> None:
    lim = _limiter()
    out = np.zeros(2)
    assert not lim.apply(np.array([0.5, -1.0]), out)  # 1 Nm per 1 ms step is allowed
    assert lim.apply(np.array([5.0, -1.0]), out)
    np.testing.assert_allclose(out, [1.5, -1.0])
    assert lim.apply(np.array([5.0, -1.0]), out)
    np.testing.assert_allclose(out, [2.5, -1.0])
    np.testing.assert_allclose(lim.applied_Nm, out)


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.zeros(3), [0.0, 0.0]])
def test_check_rejects(bad: object) -> None:
    with pytest.raises(ValueError, match="tau_Nm"):
        _limiter().check(bad)  # type: ignore[arg-type]


def test_constructor_validates() -> None:
    with pytest.raises(ParameterError):
        TorqueLimiter(np.array([0.0]), np.array([1.0]), 0.001)
    with pytest.raises(ParameterError):
        TorqueLimiter(np.array([1.0]), np.array([np.nan]), 0.001)
    with pytest.raises(ParameterError):
        TorqueLimiter(np.array([1.0]), np.array([1.0]), 0.0)
