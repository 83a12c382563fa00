"""The libfranka-like torque limits (one kernel for the controller, the emulator and the bridge)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rabic_contract.errors import ParameterError
from rabic_contract.limits import TorqueLimiter


def _limiter(rate: float = 1000.0) -> TorqueLimiter:
    return TorqueLimiter(np.array([87.0, 12.0]), np.array([rate, rate]), 0.001)


def _apply(lim: TorqueLimiter, tau: np.ndarray, out: np.ndarray) -> bool:
    lim.limit(tau, out)
    return lim.any_limited


def _check_and_apply(lim: TorqueLimiter, tau: object, out: np.ndarray) -> bool:
    lim.check_and_limit(tau, out)  # type: ignore[arg-type]
    return lim.any_limited


def test_clips_magnitude_and_flags() -> None:
    lim = _limiter(math.inf)
    out = np.zeros(2)
    assert _apply(lim, np.array([100.0, -20.0]), out)
    np.testing.assert_array_equal(out, [87.0, -12.0])
    assert not _apply(lim, np.array([10.0, -2.0]), out)
    np.testing.assert_array_equal(out, [10.0, -2.0])


def test_rate_limit_is_relative_to_last_applied() -> None:
    lim = _limiter()
    out = np.zeros(2)
    assert not _apply(lim, np.array([0.5, -1.0]), out)  # 1 Nm per 1 ms step is allowed
    assert _apply(lim, np.array([5.0, -1.0]), out)
    np.testing.assert_allclose(out, [1.5, -1.0])
    assert _apply(lim, np.array([5.0, -1.0]), out)
    np.testing.assert_allclose(out, [2.5, -1.0])
    np.testing.assert_allclose(lim.last_Nm, out)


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


@pytest.mark.parametrize("rate", [1000.0, math.inf])
def test_check_and_limit_matches_check_then_limit(rate: float) -> None:
    fused, plain = _limiter(rate), _limiter(rate)
    out_fused, out_plain = np.zeros(2), np.zeros(2)
    rng = np.random.default_rng(3)
    for _ in range(200):
        tau = rng.normal(0.0, 40.0, 2)
        plain.check(tau)
        assert _check_and_apply(fused, tau, out_fused) == _apply(plain, tau, out_plain)
        np.testing.assert_array_equal(out_fused, out_plain)
        np.testing.assert_array_equal(fused.last_Nm, plain.last_Nm)


@pytest.mark.parametrize(
    "bad",
    [np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.array([-np.inf, 0.0]), np.zeros(3), [0.0, 0.0]],
)
def test_check_and_limit_rejects_and_changes_nothing(bad: object) -> None:
    # ±inf is clipped to a finite torque, so the limited value alone would not show it
    applied = np.zeros(2)
    lim = TorqueLimiter(np.array([87.0, 12.0]), np.array([1000.0, 1000.0]), 0.001, last_Nm=applied)
    _check_and_apply(lim, np.array([0.5, -0.5]), applied)
    before = applied.copy()
    with pytest.raises(ValueError, match="tau_Nm"):
        _check_and_apply(lim, bad, applied)
    np.testing.assert_array_equal(applied, before)
    assert not lim.any_limited and not lim.limited.any()
    assert lim.last_Nm is applied


def test_check_and_limit_accepts_other_numeric_dtypes() -> None:
    lim = _limiter(math.inf)
    out = np.zeros(2)
    assert _check_and_apply(lim, np.array([100, -1]), out)
    np.testing.assert_array_equal(out, [87.0, -1.0])
    with pytest.raises(ValueError, match="dtype"):
        _check_and_apply(lim, np.array([0.0, 1.0], dtype=object), out)


def test_limits_equal_the_textbook_clamp_even_from_out_of_range_torques() -> None:
    tau_max, rate, dt = np.array([87.0, 12.0]), np.array([1000.0, 1000.0]), 0.001
    lim = TorqueLimiter(tau_max, rate, dt)
    out = np.zeros(2)
    rng = np.random.default_rng(7)
    for _ in range(500):
        applied = rng.normal(0.0, 60.0, 2)  # also beyond ±tau_max (set_last takes anything)
        tau = applied + rng.normal(0.0, 2.0, 2)
        lim.set_last(applied)
        lo = np.maximum(applied - rate * dt, -tau_max)
        hi = np.minimum(applied + rate * dt, tau_max)
        expected = np.minimum(np.maximum(tau, lo), hi)
        assert _apply(lim, tau, out) == bool(np.any(expected != tau))
        np.testing.assert_array_equal(out, expected)
