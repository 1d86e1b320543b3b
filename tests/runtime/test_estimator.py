"""VehicleEstimator: role filtering, Earth rate, decimation and correlated errors, use_for_s,
anchoring of the first sub-map in the tangent plane.

Messages are built directly (no drivers, no daemon); expected values are derived by hand in
the comments, or with the Kalman update written out in numpy for the anchoring.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from cslam_hil.config import BoatConfig, parse_config
from cslam_hil.core import chi_square_quantile
from cslam_hil.messages import (
    Attitude,
    DvlFrame,
    DvlVelocity,
    FixQuality,
    GpsFix,
    Heading,
    HeadingReference,
    ImuSample,
    Message,
    YawRate,
)
from cslam_hil.runtime.estimator import EARTH_RATE_RADPS, VehicleEstimator
from cslam_hil.runtime.geodesy import LocalTangentPlane

S = 1_000_000_000
LAT0, LON0 = 39.5517, 2.6261
LTP = LocalTangentPlane(LAT0, LON0)

_FORMATS = {
    "gps": "nmea",
    "heading": "nmea",
    "yaw_rate": "kvh",
    "velocity": "waterlinked",
    "autopilot": "mavlink",
}


def config(
    sensors: dict[str, dict[str, Any]],
    frame: dict[str, Any] | None = None,
    estimator: dict[str, Any] | None = None,
    submap: dict[str, Any] | None = None,
) -> BoatConfig:
    table: dict[str, dict[str, Any]] = {}
    for name, s in sensors.items():
        table[name] = {"format": _FORMATS[s["role"]], "port": "/dev/null", **s}
    data: dict[str, Any] = {
        "vehicle_id": 3,
        "sensors": table,
        "frame": frame or {"origin": "configured", "origin_lat_deg": LAT0, "origin_lon_deg": LON0},
        "submap": submap or {"max_duration_s": 0.0, "max_distance_m": 0.0, "max_features": 0},
    }
    if estimator:
        data["estimator"] = estimator
    return parse_config(data)


def fix(t_ns: int, e: float, n: float, std_m: float | None = None) -> GpsFix:
    lat, lon, _ = LTP.to_geodetic(e, n, 0.0)
    return GpsFix(
        host_mono_ns=t_ns,
        host_utc_ns=t_ns,
        lat_deg=lat,
        lon_deg=lon,
        quality=FixQuality.GPS,
        std_east_m=std_m,
        std_north_m=std_m,
    )


def hdt(t_ns: int, yaw_enu_rad: float, std_rad: float | None = None) -> Heading:
    return Heading(
        host_mono_ns=t_ns,
        host_utc_ns=t_ns,
        heading_rad=(math.pi / 2 - yaw_enu_rad) % (2 * math.pi),
        std_rad=std_rad,
        sentence="HDT",
    )


def gyro(t_ns: int, r_radps: float) -> ImuSample:
    return ImuSample(host_mono_ns=t_ns, host_utc_ns=t_ns, angular_rate_radps=(0.0, 0.0, r_radps))


def dvl(t_ns: int, u_mps: float) -> DvlVelocity:
    return DvlVelocity(
        host_mono_ns=t_ns,
        host_utc_ns=t_ns,
        velocity_mps=(u_mps, 0.0, 0.0),
        frame=DvlFrame.FRD,
        valid=True,
    )


def feed(est: VehicleEstimator, sensor: str, msg: Message) -> str:
    return est.apply(sensor, msg.host_mono_ns, msg).kind


# --- 1. roles ------------------------------------------------------------------------------


def test_gyrocompass_rot_does_not_reach_the_filter_the_fog_does() -> None:
    cfg = config({"fog": {"role": "yaw_rate"}, "gyro": {"role": "heading"}})
    est = VehicleEstimator(cfg)
    assert feed(est, "gyro", hdt(0, 0.3)) == "anchor"  # no GPS: opens at the heading
    assert feed(est, "fog", gyro(0, 0.01)) == "yaw_rate"
    rot = YawRate(host_mono_ns=0, host_utc_ns=0, yaw_rate_radps=0.2, sentence="ROT")
    applied = est.apply("gyro", 0, rot)
    assert applied.kind == "ignored"
    assert applied.reason == "YawRate is not used from a heading sensor"
    assert est.counters.by_kind["heading"]["ignored_yaw_rate"] == 1
    assert est.yaw_rate_radps == 0.01
    # The filter integrates the FOG's 0.01 rad/s only: after 2 s the yaw has grown 0.02 rad.
    assert est.ekf is not None
    est.ekf.advance_to(2 * S)
    assert est.ekf.pose[2] == pytest.approx(0.02, abs=1e-12)  # sub-map frame (origin yaw 0.3)
    assert est.global_pose()[0][2] == pytest.approx(0.32, abs=1e-12)


def test_each_role_uses_only_its_kinds() -> None:
    cfg = config(
        {
            "gnss": {"role": "gps"},
            "gnss2": {"role": "gps", "use_heading": True},
            "dvl": {"role": "velocity"},
            "ap": {"role": "autopilot"},
        },
        frame={"origin": "configured", "origin_lat_deg": LAT0, "origin_lon_deg": LON0},
    )
    est = VehicleEstimator(cfg)
    # A plain GNSS's HDT (maybe its course over ground) is not a heading.
    assert feed(est, "gnss", hdt(0, 0.1)) == "ignored"
    assert est.counters.by_kind["gps"]["ignored_heading"] == 1
    assert feed(est, "gnss", fix(0, 0.0, 0.0, 0.5)) == "anchor"
    assert not est.anchored  # still waiting for a heading
    # A dual-antenna receiver's, with use_heading, is: it opens the sub-map.
    assert feed(est, "gnss2", hdt(0, 0.1)) == "anchor"
    assert est.anchored
    # The DVL's or the autopilot's yaw rate are not the FOG's.
    assert feed(est, "dvl", gyro(S, 0.5)) == "ignored"
    assert feed(est, "ap", gyro(S, 0.5)) == "ignored"
    assert est.counters.by_kind["velocity"]["ignored_yaw_rate"] == 1
    assert est.counters.by_kind["autopilot"]["ignored_yaw_rate"] == 1
    assert est.yaw_rate_radps == 0.0
    # The autopilot's attitude yaw is a heading update (NED yaw 0 = north = ENU pi/2 - 0).
    att = Attitude(host_mono_ns=S, host_utc_ns=S, yaw_rad=math.pi / 2 - 0.1)
    assert feed(est, "ap", att) == "heading"
    assert feed(est, "gnss", dvl(S, 1.0)) == "ignored"
    assert est.counters.by_kind["gps"]["ignored_velocity"] == 1


def test_magnetic_heading_is_not_used_as_true() -> None:
    cfg = config({"compass": {"role": "heading"}})
    est = VehicleEstimator(cfg)
    hdg = Heading(
        host_mono_ns=0,
        host_utc_ns=0,
        heading_rad=0.5,
        reference=HeadingReference.MAGNETIC,
        sentence="HDG",
    )
    assert feed(est, "compass", hdg) == "ignored"
    assert not est.anchored
    assert est.counters.by_kind["heading"]["ignored"] == 1


# --- 2. Earth rate -------------------------------------------------------------------------


def test_earth_rate_removed_at_the_configured_latitude() -> None:
    cfg = config({"fog": {"role": "yaw_rate", "remove_earth_rate": True}})
    est = VehicleEstimator(cfg)
    feed(est, "fog", gyro(0, 0.01))
    # 7.2921150e-5 rad/s x sin(39.5517 deg) = 7.2921150e-5 x 0.636774 = 4.64343e-5 rad/s.
    assert EARTH_RATE_RADPS * math.sin(math.radians(LAT0)) == pytest.approx(4.64343e-5, rel=1e-5)
    assert est.yaw_rate_radps == pytest.approx(0.01 - 4.64343e-5, abs=1e-10)
    assert "earth_rate_unknown" not in est.counters.by_kind["yaw_rate"]
    # Without the key the rate is taken as it is.
    plain = VehicleEstimator(config({"fog": {"role": "yaw_rate"}}))
    feed(plain, "fog", gyro(0, 0.01))
    assert plain.yaw_rate_radps == 0.01


def test_earth_rate_waits_for_the_first_fix_latitude() -> None:
    cfg = config(
        {"fog": {"role": "yaw_rate", "remove_earth_rate": True}, "gnss": {"role": "gps"}},
        frame={"origin": "first_fix", "initial_yaw_deg": 0.0},
    )
    est = VehicleEstimator(cfg)
    feed(est, "fog", gyro(0, 0.0))
    feed(est, "fog", gyro(S // 100, 0.0))
    assert est.yaw_rate_radps == 0.0
    assert est.counters.by_kind["yaw_rate"]["earth_rate_unknown"] == 2
    # A fix at 60 deg S: the vertical component is negative there, so it is added back.
    southern = GpsFix(
        host_mono_ns=S, host_utc_ns=S, lat_deg=-60.0, lon_deg=10.0, quality=FixQuality.GPS
    )
    feed(est, "gnss", southern)
    feed(est, "fog", gyro(S, 0.0))
    # -7.2921150e-5 x sin(-60 deg) = +6.31516e-5 rad/s.
    assert est.yaw_rate_radps == pytest.approx(6.31516e-5, rel=1e-5)
    assert est.counters.by_kind["yaw_rate"]["earth_rate_unknown"] == 2


def test_kvh_delta_angles_with_earth_rate() -> None:
    cfg = config({"fog": {"role": "yaw_rate", "rate_hz": 1000.0, "remove_earth_rate": True}})
    est = VehicleEstimator(cfg)
    # 1e-5 rad in 1 ms = 0.01 rad/s; two frames lost before: 1e-5 rad over 3 ms.
    m = ImuSample(host_mono_ns=0, host_utc_ns=0, delta_angle_rad=(0.0, 0.0, 3e-5), missed_before=2)
    feed(est, "fog", m)
    assert est.yaw_rate_radps == pytest.approx(0.01 - 4.64343e-5, abs=1e-9)


# --- 5. anchoring -------------------------------------------------------------------------


def test_first_submap_is_the_tangent_plane_and_gps_updates_in_it_are_exact() -> None:
    cfg = config(
        {
            "gnss": {"role": "gps", "mount": {"x_m": -1.2, "y_m": 0.3}},
            "gyro": {"role": "heading", "std": 2.0},
            "dvl": {"role": "velocity"},
        },
        submap={"max_duration_s": 0.0, "max_distance_m": 50.0, "max_features": 0},
    )
    est = VehicleEstimator(cfg)
    feed(est, "gyro", hdt(0, math.pi / 2))  # bow north, variance rad(2 deg)^2
    assert feed(est, "gnss", fix(0, 100.0, 20.0, 0.5)) == "anchor"
    assert est.ekf is not None
    assert est.origin.tolist() == [0.0, 0.0, 0.0]
    assert not est.origin_cov.any()
    # Antenna a = (-1.2, 0.3) in the body; at psi = 90 deg R(psi) a = (-0.3, -1.2), so the
    # reference point is (100 + 0.3, 20 + 1.2).
    np.testing.assert_allclose(est.ekf.pose, [100.3, 21.2, math.pi / 2], atol=1e-8)
    # dp/dpsi = -R'(psi) a = (s a_x + c a_y, -c a_x + s a_y) = (a_x, a_y) at 90 deg.
    var_psi = math.radians(2.0) ** 2
    J = np.array([-1.2, 0.3])
    P0 = np.zeros((3, 3))
    P0[:2, :2] = 0.25 * np.eye(2) + var_psi * np.outer(J, J)
    P0[:2, 2] = P0[2, :2] = var_psi * J
    P0[2, 2] = var_psi
    np.testing.assert_allclose(est.ekf.pose_covariance, P0, rtol=1e-9, atol=1e-15)
    pose, cov = est.global_pose()
    np.testing.assert_allclose(pose, est.ekf.pose, atol=1e-12)
    np.testing.assert_allclose(cov, P0, rtol=1e-9, atol=1e-15)

    # A second fix at the same time: the plain EKF update with the antenna model
    # h(x) = p + R(psi) a, H = [I, R'(psi) a] = [I, -J], and the fix's own 0.25 m^2 only
    # (the old anchoring added the anchoring fix's covariance again here).
    H = np.hstack([np.eye(2), -J[:, None]])
    innovation_cov = H @ P0 @ H.T + 0.25 * np.eye(2)
    np.testing.assert_allclose(innovation_cov, 0.5 * np.eye(2), atol=1e-12)  # by hand
    K = P0 @ H.T @ np.linalg.inv(innovation_cov)
    x1 = est.ekf.pose + K @ np.array([0.4, -0.2])
    P1 = (np.eye(3) - K @ H) @ P0
    applied = est.apply("gnss", 0, fix(0, 100.4, 19.8, 0.5))
    assert applied.kind == "gps"
    assert applied.nis == pytest.approx(0.4**2 / 0.5 + 0.2**2 / 0.5, rel=1e-6)
    np.testing.assert_allclose(est.ekf.pose, x1, atol=1e-7)
    np.testing.assert_allclose(est.ekf.pose_covariance, P1, rtol=1e-7, atol=1e-14)

    # Distance in the sub-map counts from the anchor, not from the plane's origin 100 m away.
    feed(est, "dvl", dvl(S // 10, 0.0))
    assert est.maybe_close_submap(S // 10) is None


def test_without_gps_the_first_submap_opens_at_the_origin_as_before() -> None:
    est = VehicleEstimator(config({"gyro": {"role": "heading"}}))
    feed(est, "gyro", hdt(0, 0.7))
    assert est.ekf is not None
    np.testing.assert_allclose(est.origin, [0.0, 0.0, 0.7], atol=1e-12)
    assert est.ekf.pose.tolist() == [0.0, 0.0, 0.0]
    assert not est.ekf.pose_covariance.any()


# --- 4. use_for_s --------------------------------------------------------------------------


def test_use_for_s_withholds_after_the_first_message() -> None:
    cfg = config(
        {
            "gnss": {"role": "gps", "use_for_s": 60.0},
            "gyro": {"role": "heading", "use_for_s": 60.0},
            "dvl": {"role": "velocity"},
        }
    )
    est = VehicleEstimator(cfg)
    feed(est, "dvl", dvl(10 * S, 1.0))  # the estimator's first message: the clock starts
    assert feed(est, "gnss", fix(11 * S, 0.0, 0.0, 0.5)) == "anchor"
    assert feed(est, "gyro", hdt(11 * S, 0.0)) == "anchor"
    assert feed(est, "gnss", fix(69 * S, 58.0, 0.0, 0.5)) == "gps"  # 59 s after the first
    assert feed(est, "gnss", fix(70 * S, 59.0, 0.0, 0.5)) == "ignored"  # 60 s: withheld
    assert feed(est, "gyro", hdt(70 * S, 0.0)) == "ignored"
    assert feed(est, "dvl", dvl(70 * S, 1.0)) == "velocity"  # no limit on the DVL
    assert est.counters.by_kind["gps"]["withheld"] == 1
    assert est.counters.by_kind["heading"]["withheld"] == 1


# --- 3. decimation and correlated errors ---------------------------------------------------


class _Spy:
    """Records the covariance each GPS / heading update hands to the filter."""

    def __init__(self, est: VehicleEstimator) -> None:
        assert est.ekf is not None
        ekf = est.ekf
        self.gps: list[np.ndarray] = []
        self.heading: list[float] = []
        gps, heading = ekf.update_gps, ekf.update_heading

        def update_gps(z: Any, cov: Any) -> Any:
            self.gps.append(np.array(cov))
            return gps(z, cov)

        def update_heading(psi: float, var: float) -> Any:
            self.heading.append(var)
            return heading(psi, var)

        ekf.update_gps = update_gps  # type: ignore[method-assign]
        ekf.update_heading = update_heading  # type: ignore[method-assign]


def test_min_interval_decimates_gps_fixes() -> None:
    cfg = config(
        {"gnss": {"role": "gps", "min_interval_s": 5.0}},
        frame={
            "origin": "configured",
            "origin_lat_deg": LAT0,
            "origin_lon_deg": LON0,
            "initial_yaw_deg": 0.0,
        },
    )
    est = VehicleEstimator(cfg)
    kinds = [feed(est, "gnss", fix(k * S, 0.0, 0.0, 0.5)) for k in range(12)]
    # 0 anchors, 5 and 10 are used, the nine between are skipped.
    assert kinds == ["anchor"] + ["ignored"] * 4 + ["gps"] + ["ignored"] * 4 + ["gps", "ignored"]
    assert est.counters.by_kind["gps"]["decimated"] == 9
    assert est.counters.by_kind["gps"]["accepted"] == 2
    # 5 % slack for stamp jitter: 14.8 s (4.8 s after 10, 4 % early) is used.
    assert feed(est, "gnss", fix(int(14.8 * S), 0.0, 0.0, 0.5)) == "gps"
    assert feed(est, "gnss", fix(int(19.5 * S), 0.0, 0.0, 0.5)) == "ignored"  # 4.7 s: 6 % early


def test_gps_variance_is_inflated_by_the_correlation_time_over_the_spacing() -> None:
    # White 0.5 m (from GST), bias 2 m with tau 60 s, fixes at 1 Hz, one used per 5 s.
    gnss = {
        "role": "gps",
        "rate_hz": 1.0,
        "min_interval_s": 5.0,
        "correlated_std": 2.0,
        "correlation_time_s": 60.0,
    }
    frame = {
        "origin": "configured",
        "origin_lat_deg": LAT0,
        "origin_lon_deg": LON0,
        "initial_yaw_deg": 0.0,
        "initial_yaw_std_deg": 1.0,
    }
    est = VehicleEstimator(config({"gnss": gnss}, frame=frame))
    feed(est, "gnss", fix(0, 0.0, 0.0, 0.5))
    assert est.ekf is not None
    # The anchor: dt_used = max(5 s, 1 / 1 Hz) = 5 s -> 0.25 + 4 x 60 / 5 = 48.25 m^2.
    assert est.ekf.pose_covariance[0, 0] == pytest.approx(48.25, rel=1e-12)
    assert est.ekf.pose_covariance[1, 1] == pytest.approx(48.25, rel=1e-12)
    spy = _Spy(est)
    for k in range(1, 11):
        feed(est, "gnss", fix(k * S, 0.0, 0.0, 0.5))
    # Used at 5 s and 10 s, 5 s after the last: 48.25 m^2 again.
    assert len(spy.gps) == 2
    for cov in spy.gps:
        np.testing.assert_allclose(cov, np.diag([48.25, 48.25]), rtol=1e-12, atol=1e-12)
    # 7.5 s later (the receiver stopped for a while): 0.25 + 4 x 60 / 7.5 = 32.25 m^2.
    feed(est, "gnss", fix(int(17.5 * S), 0.0, 0.0, 0.5))
    assert spy.gps[-1][0, 0] == pytest.approx(32.25, rel=1e-9)
    # After a gap longer than tau the bias has decorrelated: factor 1, 0.25 + 4 = 4.25 m^2.
    feed(est, "gnss", fix(int(97.5 * S), 0.0, 0.0, 0.5))
    assert spy.gps[-1][0, 0] == pytest.approx(4.25, rel=1e-12)
    assert est.absolute_variance_factor("gnss", "gps", int(127.5 * S)) == pytest.approx(
        2.0, rel=1e-12
    )


def test_heading_variance_is_inflated_in_degrees() -> None:
    gyro_cfg = {
        "role": "heading",
        "std": 0.5,
        "min_interval_s": 2.0,
        "correlated_std": 1.0,
        "correlation_time_s": 30.0,
    }
    est = VehicleEstimator(config({"gyro": gyro_cfg}))
    feed(est, "gyro", hdt(0, 0.2))
    assert est.ekf is not None
    # The updates after the anchoring heading come 2 s apart (the others are decimated):
    # factor 30 / 2 = 15, variance rad(0.5)^2 + rad(1)^2 x 15.
    expected = math.radians(0.5) ** 2 + math.radians(1.0) ** 2 * 15.0
    spy = _Spy(est)
    for k in range(1, 5):
        feed(est, "gyro", hdt(k * S, 0.2))
    assert len(spy.heading) == 2  # at 2 s and 4 s
    assert spy.heading == pytest.approx([expected, expected], rel=1e-12)
    assert est.counters.by_kind["heading"]["decimated"] == 2


def _gm_run(
    rng: np.random.Generator, inflate: bool, duration_s: int, tau_s: float
) -> tuple[float, float]:
    """One straight run east at 1 m/s with DVL and FOG (exact) and 1 Hz fixes whose error
    is 0.3 m white plus a 1.5 m Gauss-Markov bias with time constant tau_s. Returns the pose
    NEES (3 dof) at the end and the position NEES (2 dof)."""
    white, bias_std = 0.3, 1.5
    yaw_std_deg = 1.0
    gnss: dict[str, Any] = {"role": "gps", "rate_hz": 1.0}
    if inflate:
        gnss |= {"correlated_std": bias_std, "correlation_time_s": tau_s}
    yaw0 = math.radians(yaw_std_deg) * rng.standard_normal()  # truth yaw 0, the config's error
    frame = {
        "origin": "configured",
        "origin_lat_deg": LAT0,
        "origin_lon_deg": LON0,
        "initial_yaw_deg": math.degrees(yaw0),
        "initial_yaw_std_deg": yaw_std_deg,
    }
    cfg = config(
        {"gnss": gnss, "dvl": {"role": "velocity"}, "fog": {"role": "yaw_rate"}},
        frame=frame,
        estimator={"velocity_u_noise_density": 0.02, "velocity_v_noise_density": 0.02},
    )
    est = VehicleEstimator(cfg)
    a = math.exp(-1.0 / tau_s)
    b = bias_std * rng.standard_normal(2)  # stationary from the start
    for k in range(duration_s * 2 + 1):
        t = k * S // 2
        feed(est, "dvl", dvl(t, 1.0))
        feed(est, "fog", gyro(t, 0.0))
        if k % 2 == 0:
            if k:
                b = a * b + math.sqrt(1 - a * a) * bias_std * rng.standard_normal(2)
            e, n = (
                k / 2 + b[0] + white * rng.standard_normal(),
                b[1] + white * rng.standard_normal(),
            )
            feed(est, "gnss", fix(t, e, n, white))
    pose, cov = est.global_pose()
    err = pose - np.array([float(duration_s), 0.0, 0.0])
    err[2] = math.remainder(err[2], 2 * math.pi)
    return float(err @ np.linalg.solve(cov, err)), float(
        err[:2] @ np.linalg.solve(cov[:2, :2], err[:2])
    )


@pytest.mark.cpu_bound  # only computes: runs in the parallel pass
def test_correlated_gps_errors_nees_consistent_only_with_inflation() -> None:
    # 40 runs of 60 s with tau 30 s (a span where max(1, tau / dt) is a fair bound, see
    # absolute_variance_factor). With inflation the average pose NEES is below the 99.5 %
    # quantile of chi2(3 x 40) / 40 (not overconfident) and not below half the 3 dof (not
    # uselessly conservative; the bound is somewhat conservative over 2 tau, ~2.3 here on
    # several seed sets). Without it the filter believes the average of 60 fixes that share
    # one bias, and is far above.
    runs, duration_s, tau_s = 40, 60, 30.0
    hi = chi_square_quantile(0.995, 3 * runs) / runs
    inflated = [
        _gm_run(np.random.default_rng(100 + i), True, duration_s, tau_s)[0] for i in range(runs)
    ]
    plain = [
        _gm_run(np.random.default_rng(100 + i), False, duration_s, tau_s)[0] for i in range(runs)
    ]
    nees_in, nees_out = float(np.mean(inflated)), float(np.mean(plain))
    assert 1.5 <= nees_in <= hi, (nees_in, hi)
    assert nees_out > 10.0 * hi, (nees_out, hi)
