"""The ENU (x, y, psi) covariance as MAVLink's NED 6x6 upper triangle."""

from __future__ import annotations

import numpy as np

from cslam_hil.runtime.mavlink_out import (
    TILT_VARIANCE_RAD2,
    Z_VARIANCE_M2,
    enu_to_ned_covariance6,
)


def test_enu_to_ned_covariance6_against_the_rotated_matrix() -> None:
    # NED (x, y, z, roll, pitch, yaw) = T @ ENU (e, n, psi) with x = n, y = e, yaw = -psi;
    # the 6x6 is T C T^T plus the fixed z and tilt variances.
    cov = np.array([[4.0, 0.5, -0.3], [0.5, 9.0, 0.2], [-0.3, 0.2, 0.01]])
    T = np.zeros((6, 3))
    T[0, 1] = T[1, 0] = 1.0
    T[5, 2] = -1.0
    full = T @ cov @ T.T
    full[2, 2] = Z_VARIANCE_M2
    full[3, 3] = full[4, 4] = TILT_VARIANCE_RAD2
    want = [full[i, j] for i in range(6) for j in range(i, 6)]
    got = enu_to_ned_covariance6(tuple(cov.reshape(-1).tolist()))
    assert len(got) == 21
    assert got == want
    assert got[0] == 9.0  # north variance first
    assert got[5] == -0.2  # north-yaw: sign of yaw flips
