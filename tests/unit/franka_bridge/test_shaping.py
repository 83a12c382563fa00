"""The last torque checks before libfranka: finite, 87 / 12 Nm, 1000 Nm/s."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from franka_bridge.shaping import ROUNDING_SLACK_Nm, TorqueShaper

TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
RATE = np.full(7, 1000.0)
DT = 0.001
STEP = 1000.0 * DT  # largest change per 1 ms cycle [Nm]


def _shaper() -> TorqueShaper:
    return TorqueShaper(TAU_MAX, RATE, DT)


def test_a_new_motion_ramps_from_zero_at_the_rate_limit() -> None:
    sh = _shaper()
    target = np.array([5.0, -5.0, 0.5, 0.0, 2.0, -0.3, 0.0])
    out = sh.shape(target).copy()
    np.testing.assert_allclose(out, [1.0, -1.0, 0.5, 0.0, 1.0, -0.3, 0.0])
    assert sh.limited
    for _ in range(4):
        out = sh.shape(target).copy()
    np.testing.assert_allclose(out, target)
    assert not sh.limited


def test_a_request_off_the_rate_bound_by_float32_rounding_passes_unchanged() -> None:
    """A controller limits its rate from the robot's tau_J_d, which comes in float32: its
    bound differs from the bridge's (from the torque sent, float64) by the rounding, and such
    a request is sent as it is; one beyond the bound by more is clipped to it exactly."""
    sh = _shaper()
    sent = np.array([-4.269987956501263, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(5):  # walk there at ≤ 1 Nm per cycle
        sh.shape(sent)
    np.testing.assert_array_equal(sh.last_Nm, sent)
    ref = sent.astype(np.float32).astype(np.float64)  # what the robot reports having applied
    request = ref - STEP  # the controller at its own rate bound: -5.269988059997559
    out = sh.shape(request).copy()
    np.testing.assert_array_equal(out, request)
    assert not sh.limited
    np.testing.assert_array_equal(sh.last_Nm, request)
    beyond = request - np.array([STEP + 0.001, 0, 0, 0, 0, 0, 0])  # 1 mNm past the next bound
    out = sh.shape(beyond).copy()
    assert out[0] == request[0] - STEP and sh.limited  # clipped to the bound exactly
    np.testing.assert_array_equal(out[1:], beyond[1:])


def test_saturates_to_the_fr3_limits() -> None:
    sh = _shaper()
    request = np.array([500.0, -500.0, 90.0, -90.0, 20.0, -20.0, 12.5])
    for _ in range(200):
        out = sh.shape(request)
    np.testing.assert_array_equal(out, [87.0, -87.0, 87.0, -87.0, 12.0, -12.0, 12.0])


@pytest.mark.parametrize(
    "bad",
    [
        np.array([np.nan, 0, 0, 0, 0, 0, 0]),
        np.array([0, 0, 0, 0, 0, 0, np.inf]),
        np.array([0, 0, 0, 0, 0, 0, -np.inf]),
        np.zeros(6),
        np.zeros((7, 1)),
        np.array(["a"] * 7),
    ],
)
def test_non_finite_or_misshapen_requests_hold_the_last_torque(bad: np.ndarray) -> None:
    sh = _shaper()
    good = np.full(7, 0.5)
    sh.shape(good)
    out = sh.shape(bad)
    np.testing.assert_array_equal(out, good)
    assert sh.guarded == 1
    np.testing.assert_array_equal(sh.last_Nm, good)


def test_reset_starts_from_zero_again() -> None:
    sh = _shaper()
    for _ in range(20):
        sh.shape(np.full(7, 10.0))
    sh.reset()
    np.testing.assert_array_equal(sh.last_Nm, np.zeros(7))
    np.testing.assert_allclose(sh.shape(np.full(7, 10.0)), np.full(7, 1.0))


def test_last_is_read_only() -> None:
    sh = _shaper()
    with pytest.raises(ValueError, match="read-only"):
        sh.last_Nm[0] = 1.0


_value = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, 1e300, -1e300, 86.999, 87.001, 12.0001]),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(_value, min_size=7, max_size=7), min_size=1, max_size=40))
def test_whatever_is_requested_what_is_sent_is_finite_limited_and_rate_limited(
    requests: list[list[float]],
) -> None:
    sh = _shaper()
    prev = np.zeros(7)
    for req in requests:
        out = sh.shape(np.array(req, dtype=np.float64)).copy()
        assert np.all(np.isfinite(out))
        assert np.all(np.abs(out) <= TAU_MAX)
        assert np.all(np.abs(out - prev) <= STEP * (1 + 1e-12) + ROUNDING_SLACK_Nm)
        prev = out
