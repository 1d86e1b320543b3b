"""SE(2) through the Python API, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cslam_hil import core


def test_compose_quarter_turns_hand_computed() -> None:
    # a = (1, 2, 90 deg); b = (3, 0, 90 deg) lies 3 m along a's x axis, i.e. +y in the world.
    out = core.compose([1.0, 2.0, math.pi / 2], [3.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(out, [1.0, 5.0, math.pi], atol=1e-12)


def test_compose_wraps_heading() -> None:
    out = core.compose([0.0, 0.0, 3.0], [0.0, 0.0, 0.5])
    assert out[2] == pytest.approx(3.5 - 2 * math.pi, abs=1e-12)


def test_inverse_hand_computed() -> None:
    # The inverse of (2, 0, 90 deg): the world origin seen from that frame is at (0, 2).
    np.testing.assert_allclose(
        core.inverse([2.0, 0.0, math.pi / 2]), [0.0, 2.0, -math.pi / 2], atol=1e-12
    )


def test_between_hand_computed() -> None:
    # b = (1, 1, 0) seen from a = (1, 0, 90 deg): 1 m ahead, heading -90 deg.
    np.testing.assert_allclose(
        core.between([1.0, 0.0, math.pi / 2], [1.0, 1.0, 0.0]), [1.0, 0.0, -math.pi / 2], atol=1e-12
    )


def test_transform_point_single_and_batch() -> None:
    pose = [1.0, 1.0, math.pi / 2]
    np.testing.assert_allclose(core.transform_point(pose, [2.0, 0.0]), [1.0, 3.0], atol=1e-12)
    pts = np.array([[2.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_allclose(
        core.transform_point(pose, pts), [[1.0, 3.0], [0.0, 1.0], [1.0, 1.0]], atol=1e-12
    )
    np.testing.assert_allclose(
        core.inverse_transform_point(pose, [1.0, 3.0]), [2.0, 0.0], atol=1e-12
    )


def test_transform_point_jacobians_hand_computed() -> None:
    # At psi = 0 and m = (2, 3): d out / d psi = (-m_y, m_x), d out / d m = I.
    _, J_out_a, J_out_m = core.transform_point_jacobians([0.0, 0.0, 0.0], [2.0, 3.0])
    np.testing.assert_allclose(J_out_a, [[1.0, 0.0, -3.0], [0.0, 1.0, 2.0]], atol=1e-12)
    np.testing.assert_allclose(J_out_m, np.eye(2), atol=1e-12)


def test_compose_jacobians_hand_computed() -> None:
    # a = (0, 0, 90 deg), b = (1, 0, 0): J_out_a's psi column is (-s bx - c by, c bx - s by).
    _, J_out_a, J_out_b = core.compose_jacobians([0.0, 0.0, math.pi / 2], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(J_out_a, [[1, 0, -1], [0, 1, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(J_out_b, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)


def test_exp_quarter_circle_and_log_round_trip() -> None:
    # Driving pi/2 m along a unit circle turns 90 deg and ends at (1, 1).
    np.testing.assert_allclose(
        core.exp([math.pi / 2, 0.0, math.pi / 2]), [1.0, 1.0, math.pi / 2], atol=1e-12
    )
    np.testing.assert_allclose(
        core.log([1.0, 1.0, math.pi / 2]), [math.pi / 2, 0.0, math.pi / 2], atol=1e-12
    )
    rng = np.random.default_rng(3)
    for _ in range(50):
        tau = rng.uniform([-5, -5, -3.1], [5, 5, 3.1])
        np.testing.assert_allclose(core.log(core.exp(tau)), tau, atol=1e-9)


def test_batch_compose_matches_single() -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform(-3, 3, size=(20, 3))
    b = rng.uniform(-3, 3, size=(20, 3))
    batch = core.compose(a, b)
    for i in range(20):
        np.testing.assert_allclose(batch[i], core.compose(a[i], b[i]), atol=1e-12)
    # A single pose broadcasts against a stack.
    np.testing.assert_allclose(core.between(a[0], b)[3], core.between(a[0], b[3]), atol=1e-12)


def test_wrap_angle_elementwise() -> None:
    out = core.wrap_angle(np.array([[math.pi, -math.pi], [3 * math.pi, 0.25 + 2 * math.pi]]))
    np.testing.assert_allclose(out, [[math.pi, math.pi], [math.pi, 0.25]], atol=1e-12)


def test_wrong_shapes_raise_value_error() -> None:
    with pytest.raises(ValueError, match="shape"):
        core.compose([1.0, 2.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="row counts differ"):
        core.compose(np.zeros((3, 3)), np.zeros((4, 3)))


def test_compose_covariance_matches_monte_carlo() -> None:
    # Small uncertainties (where first order holds): the sample covariance of composed
    # samples agrees with the propagated one within the sampling error (< 1 % at 40 000).
    rng = np.random.default_rng(7)
    a, b = np.array([10.0, -4.0, 0.7]), np.array([25.0, 6.0, -0.3])
    P_a = np.array([[0.04, 0.01, 5e-4], [0.01, 0.09, -5e-4], [5e-4, -5e-4, 1e-4]])
    P_b = np.array([[0.25, -0.05, 0.0], [-0.05, 0.16, 0.003], [0.0, 0.003, 4e-4]])
    pose, P = core.compose_covariance(a, P_a, b, P_b)
    np.testing.assert_allclose(pose, core.compose(a, b), atol=1e-12)
    assert np.array_equal(P, P.T)
    n = 40_000
    sa = rng.multivariate_normal(a, P_a, n)
    sb = rng.multivariate_normal(b, P_b, n)
    out = core.compose(sa, sb)
    d = out - pose
    d[:, 2] = core.wrap_angle(d[:, 2])
    sample = d.T @ d / n
    # Errors on the scale of correlation coefficients, so the heading entries count too.
    scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
    assert (np.abs(sample - P) / scale).max() < 0.03
    with pytest.raises(ValueError, match="P_b"):
        core.compose_covariance(a, P_a, b, np.eye(2))
