"""The EKF core refuses absurd times and inputs with a clear error instead of integrating
for centuries or going non-finite (issue 17, item 9)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from cslam_hil.core import EkfSlam
from cslam_hil.core.ekf import EventKind

FAR = 2**63 - 1


def _finite(ekf: EkfSlam) -> bool:
    return bool(np.isfinite(ekf.state).all() and np.isfinite(ekf.covariance).all())


def test_advance_to_the_end_of_time_returns_an_error_at_once() -> None:
    ekf = EkfSlam()
    ekf.set_velocity(0, 1.0, 0.0)
    start = time.monotonic()
    with pytest.raises(ValueError, match="more than a day after the filter's time 0"):
        ekf.advance_to(FAR)
    assert time.monotonic() - start < 1.0
    assert ekf.time_ns == 0  # untouched
    ekf.advance_to(3_600 * 10**9)  # an hour is a time span, not an error
    assert ekf.time_ns == 3_600 * 10**9


def test_run_with_an_absurd_time_span_returns_an_error_and_changes_nothing() -> None:
    ekf = EkfSlam()
    t = np.array([0, 10**9, FAR], dtype=np.int64)
    kind = np.array([EventKind.VELOCITY, EventKind.SAMPLE, EventKind.SAMPLE], dtype=np.int32)
    values = np.zeros((3, 5))
    values[0, 0] = 1.0
    start = time.monotonic()
    with pytest.raises(ValueError, match="event 2 is more than a day after"):
        ekf.run(t, kind, values)
    assert time.monotonic() - start < 1.0
    assert ekf.time_ns == 0
    assert np.array_equal(ekf.state, np.zeros(3))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (
            lambda e: e.set_velocity(0, 1e300, 0.0),
            "velocity must be within 1e3 m/s, got \\(1e\\+300",
        ),
        (lambda e: e.set_yaw_rate(0, -1e300), "yaw rate must be within 1e3 rad/s"),
        (lambda e: e.predict(0.1, (1e300, 0.0), 0.0), "velocity must be within"),
        (lambda e: e.predict(1e300, (1.0, 0.0), 0.0), "dt_s must be in \\(0, 86400\\] s"),
        (lambda e: e.set_velocity(FAR, 1.0, 0.0), None),  # at its limit, fine without delay
        (lambda e: e.update_gps((1e300, 0.0), np.eye(2)), "within 1e8 m of the map origin"),
        (
            lambda e: e.update_range_bearing(np.array([[1e300, 0.1]]), covariance=np.eye(2)),
            "range of row 0 \\(1e\\+300 m\\) is beyond 1e6 m",
        ),
    ],
)
def test_absurd_inputs_are_refused_and_the_state_stays_finite(
    call: object, match: str | None
) -> None:
    ekf = EkfSlam()
    if match is None:
        call(ekf)  # type: ignore[operator]
    else:
        with pytest.raises(ValueError, match=match):
            call(ekf)  # type: ignore[operator]
    ekf.advance_to(10**9)
    assert _finite(ekf)


def test_run_refuses_an_absurd_velocity_before_applying_anything() -> None:
    ekf = EkfSlam()
    t = np.array([0, 10**8, 2 * 10**8], dtype=np.int64)
    kind = np.array([EventKind.VELOCITY, EventKind.VELOCITY, EventKind.SAMPLE], dtype=np.int32)
    values = np.zeros((3, 5))
    values[0, 0] = 1.0
    values[1, 0] = 1e300
    with pytest.raises(ValueError, match="event 1: velocity must be within"):
        ekf.run(t, kind, values)
    assert ekf.time_ns == 0
    # A non-finite velocity keeps its meaning in a batch: a dropout, not an error.
    values[1, 0] = np.nan
    ekf.run(t, kind, values)
    assert _finite(ekf)


def test_a_late_input_near_the_end_of_time_does_not_overflow() -> None:
    from cslam_hil.core import EkfSlamOptions

    ekf = EkfSlam(EkfSlamOptions(input_delay_ns=1000))
    with pytest.raises(ValueError, match="overflows int64"):
        ekf.set_yaw_rate(FAR - 10, 0.1)
