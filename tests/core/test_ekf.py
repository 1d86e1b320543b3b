"""EKF-SLAM through the Python API: shapes, errors, and small scenarios against hand values."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from cslam_hil import core
from cslam_hil.core import EkfSlam, EkfSlamOptions, EventKind, UpdateResult

# --- options ------------------------------------------------------------------------------


def test_default_options_validate() -> None:
    EkfSlamOptions().validate()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("range_sigma_m", 0.0),
        ("bearing_sigma_rad", -1.0),
        ("individual_gate_probability", 1.0),
        ("delete_after_misses", 0),
        ("field_of_view_rad", 7.0),
        ("max_prediction_step_s", 0.0),
    ],
)
def test_validate_names_the_bad_field(field: str, value: float) -> None:
    options = EkfSlamOptions(**{field: value})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=field):
        options.validate()
    with pytest.raises(ValueError, match=field):
        EkfSlam(options)


def test_unknown_association_mode_is_rejected() -> None:
    with pytest.raises(ValueError, match="association"):
        EkfSlamOptions(association="greedy").validate()  # type: ignore[arg-type]


def test_options_mirror_every_core_field() -> None:
    # Every field of the C++ options struct has a Python twin with the same default.
    from cslam_hil import _core

    core_options = _core.EkfSlamOptions()
    names = {n for n in dir(core_options) if not n.startswith("_") and n != "validate"}
    py = EkfSlamOptions()
    assert names == set(EkfSlamOptions.__dataclass_fields__)
    for name in names - {"association"}:
        assert getattr(core_options, name) == pytest.approx(getattr(py, name)), name
    assert core_options.association == 1
    assert py.association == "nearest"


# --- chi-square ---------------------------------------------------------------------------


def test_chi_square_quantiles_hand_values() -> None:
    assert core.chi_square_quantile(0.95, 2) == pytest.approx(-2 * math.log(0.05), rel=1e-14)
    assert core.chi_square_quantile(0.95, 1) == pytest.approx(3.841458820694124, rel=1e-10)
    assert core.chi_square_cdf(core.chi_square_quantile(0.3, 17), 17) == pytest.approx(0.3)


# --- construction, shapes, errors ---------------------------------------------------------


def test_shapes_of_a_fresh_filter() -> None:
    f = EkfSlam(EkfSlamOptions(), pose=(1.0, 2.0, 0.5), pose_covariance=np.eye(3) * 0.1)
    np.testing.assert_array_equal(f.pose, [1.0, 2.0, 0.5])
    assert f.pose_covariance.shape == (3, 3)
    assert f.state.shape == (3,)
    assert f.covariance.shape == (3, 3)
    assert f.feature_ids.shape == (0,)
    assert f.feature_ids.dtype == np.int64
    assert f.feature_positions.shape == (0, 2)
    assert f.feature_covariances.shape == (0, 2, 2)
    assert f.vehicle_state_dim == 3
    assert f.time_ns == 0
    np.testing.assert_array_equal(f.odometry_scale, [1.0, 1.0])


def test_bad_shapes_raise_value_error() -> None:
    with pytest.raises(ValueError, match="pose"):
        EkfSlam(pose=(0.0, 0.0))
    with pytest.raises(ValueError, match="pose_covariance"):
        EkfSlam(pose_covariance=np.eye(2))
    with pytest.raises(ValueError, match="positive semi-definite"):
        EkfSlam(pose_covariance=-np.eye(3))
    f = EkfSlam(EkfSlamOptions(association="known"), pose_covariance=np.eye(3) * 0.01)
    with pytest.raises(ValueError, match="observations"):
        f.update_range_bearing(np.zeros((2, 3)), [1, 2])
    with pytest.raises(ValueError, match="ids"):
        f.update_range_bearing([[5.0, 0.1]], [1, 2])
    with pytest.raises(ValueError, match="ids"):
        f.update_range_bearing([[5.0, 0.1]], np.array([1.5]))
    with pytest.raises(ValueError, match="known"):
        f.update_range_bearing([[5.0, 0.1]])  # known association needs ids
    with pytest.raises(ValueError, match="ids must be >= 0"):
        f.update_range_bearing([[5.0, 0.1]], [-3])
    with pytest.raises(ValueError, match="covariance"):
        f.update_gps([0.0, 0.0], np.eye(3))
    with pytest.raises(ValueError, match="variance_rad2"):
        f.update_heading(0.0, 0.0)
    with pytest.raises(ValueError, match="dt_s"):
        f.predict(-1.0, (1.0, 0.0), 0.0)


# --- hand-computed scenarios --------------------------------------------------------------


def test_prediction_hand_values() -> None:
    # 1 s straight ahead at 2 m/s from heading 90 degrees: 2 m north; the surge noise
    # (0.1 m/s/sqrt(Hz)) becomes north variance 0.01 m^2, the sway noise east variance.
    opts = EkfSlamOptions(
        velocity_u_noise_density=0.1, velocity_v_noise_density=0.2, yaw_rate_noise_density=0.0
    )
    f = EkfSlam(opts, pose=(0.0, 0.0, math.pi / 2))
    f.predict(1.0, (2.0, 0.0), 0.0)
    np.testing.assert_allclose(f.pose, [0.0, 2.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(
        f.pose_covariance, np.diag([0.04, 0.01, 0.0]), atol=1e-15, rtol=1e-12
    )
    assert f.time_ns == 1_000_000_000


def test_gps_and_heading_updates_hand_values() -> None:
    f = EkfSlam(pose=(0.0, 0.0, 0.0), pose_covariance=np.diag([1.0, 1.0, 0.1]))
    r = f.update_gps([1.0, 0.0], np.eye(2))
    # Scalar Kalman filter per axis: gain 1/2, posterior 0.5, NIS = 1^2 / 2.
    assert r == UpdateResult(
        accepted=True, nis=pytest.approx(0.5), reason="accepted", feature_id=None
    )
    np.testing.assert_allclose(f.pose, [0.5, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(np.diag(f.pose_covariance), [0.5, 0.5, 0.1], atol=1e-15)
    h = f.update_heading(0.2, 0.1)
    assert h.accepted
    assert h.nis == pytest.approx(0.04 / 0.2)
    assert f.pose[2] == pytest.approx(0.1)
    assert f.pose_covariance[2, 2] == pytest.approx(0.05)
    # An outlier is a normal, gated outcome that leaves the state alone.
    g = f.update_gps([100.0, 0.0], np.eye(2))
    assert (g.accepted, g.reason) == (False, "gated")
    assert g.nis == pytest.approx(99.5**2 / 1.5)
    assert f.counts["gated"] == 1
    assert f.counts["accepted"] == 2


def test_feature_initialization_hand_values() -> None:
    # From the exact origin, a feature 5 m to port: position (0, 5); the range variance lies
    # along y and the bearing variance (rho sigma_beta)^2 along x.
    f = EkfSlam(EkfSlamOptions(association="known"))
    (r,) = f.update_range_bearing([[5.0, math.pi / 2]], [42], np.diag([0.01, 0.0004]))
    assert r.reason == "initialized"
    assert r.feature_id == 42
    assert math.isnan(r.nis)
    np.testing.assert_array_equal(f.feature_ids, [42])
    np.testing.assert_allclose(f.feature_positions, [[0.0, 5.0]], atol=1e-12)
    np.testing.assert_allclose(f.feature_covariances[0], np.diag([0.01, 0.01]), atol=1e-15)
    assert f.state.shape == (5,)
    assert f.feature_confirmed.tolist() == [True]  # known labels are trusted
    # Re-observing it 0.1 m shorter moves the feature by half that (equal prior and noise).
    (u,) = f.update_range_bearing([[4.9, math.pi / 2]], [42], np.diag([0.01, 0.0004]))
    assert u.accepted
    assert u.feature_id == 42
    assert u.nis == pytest.approx(0.1**2 / 0.02)
    np.testing.assert_allclose(f.feature_positions, [[0.0, 4.95]], atol=1e-12)


def test_unknown_association_creates_tentative_features_and_promotes() -> None:
    opts = EkfSlamOptions(association="jcbb", promote_after_observations=1)
    f = EkfSlam(opts, pose_covariance=np.eye(3) * 1e-4)
    z = np.array([[5.0, 0.2], [7.0, -1.0]])
    first = f.update_range_bearing(z)
    assert [r.reason for r in first] == ["initialized", "initialized"]
    assert f.feature_confirmed.tolist() == [False, False]
    second = f.update_range_bearing(z[::-1].copy())
    assert [r.feature_id for r in second] == [1, 0]
    assert f.feature_confirmed.tolist() == [True, True]
    np.testing.assert_array_equal(f.associate(z, mode="nearest"), [0, 1])
    np.testing.assert_array_equal(f.associate(z, mode="jcbb"), [0, 1])
    np.testing.assert_array_equal(f.associate([[30.0, 2.0]], mode="jcbb"), [-1])


def test_multi_rate_inputs_and_advance() -> None:
    f = EkfSlam(EkfSlamOptions(max_prediction_step_s=10.0))
    f.set_velocity(0, 1.0, 0.0)
    f.set_yaw_rate(0, 0.0)
    f.set_velocity(500_000_000, 3.0, 0.0)
    f.advance_to(1_000_000_000)
    assert f.pose[0] == pytest.approx(0.5 + 1.5)
    assert f.time_ns == 1_000_000_000
    assert f.health["velocity_dropout_s"] == 0.0


# --- batch --------------------------------------------------------------------------------


def _events() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t, kind, values, fid = [], [], [], []
    landmarks = np.array([[4.0, 1.0], [2.0, 5.0], [-3.0, 3.0]])
    pose = np.zeros(3)
    for k in range(30):
        tk = k * 100_000_000
        t.append(tk)
        kind.append(EventKind.ODOMETRY)
        values.append([1.0, 0.1, 0, 0, 0])
        fid.append(-1)
        if k % 10 == 9:
            for j, m in enumerate(landmarks):
                d = m - pose[:2]
                t.append(tk)
                kind.append(EventKind.RANGE_BEARING)
                values.append([np.hypot(*d), math.atan2(d[1], d[0]) - pose[2], 0, 0, 0])
                fid.append(j)
            t.append(tk)
            kind.append(EventKind.SAMPLE)
            values.append([0, 0, 0, 0, 0])
            fid.append(-1)
        # The filter's own midpoint model, noise free.
        psi_m = pose[2] + 0.05 * 0.1
        pose = pose + np.array([0.1 * math.cos(psi_m), 0.1 * math.sin(psi_m), 0.01])
    return np.array(t), np.array(kind), np.array(values, dtype=float), np.array(fid)


def test_run_layout_and_agreement_with_call_by_call() -> None:
    t, kind, values, fid = _events()
    opts = EkfSlamOptions(association="known")
    batch = EkfSlam(opts, pose_covariance=np.eye(3) * 1e-4)
    out = batch.run(t, kind, values, fid)
    n = t.size
    assert out.t_ns.shape == (n,)
    assert out.poses.shape == (n, 3)
    assert out.pose_covariances.shape == (n, 3, 3)
    assert out.nis.shape == out.outcome.shape == out.feature_id.shape == (n,)
    rb = kind == EventKind.RANGE_BEARING
    assert out.counts["RANGE_BEARING"]["initialized"] == 3
    assert out.counts["RANGE_BEARING"]["accepted"] == 6
    assert np.all(out.outcome[~rb] == -1)
    assert np.all(np.isnan(out.nis[~rb]))
    np.testing.assert_array_equal(out.feature_id[rb], fid[rb])
    assert RunResult_reason(out.outcome[rb][0]) == "initialized"
    # Noise-free data: the estimate stays on the truth.
    np.testing.assert_allclose(batch.feature_positions[:, :], [[4, 1], [2, 5], [-3, 3]], atol=1e-9)

    step = EkfSlam(opts, pose_covariance=np.eye(3) * 1e-4)
    i = 0
    while i < n:
        step.advance_to(int(t[i]))
        if kind[i] == EventKind.ODOMETRY:
            step.set_velocity(int(t[i]), values[i, 0], 0.0)
            step.set_yaw_rate(int(t[i]), values[i, 1])
        elif kind[i] == EventKind.RANGE_BEARING:
            j = i
            while j < n and kind[j] == EventKind.RANGE_BEARING and t[j] == t[i]:
                j += 1
            step.update_range_bearing(values[i:j, :2].copy(), fid[i:j])
            i = j
            continue
        i += 1
    np.testing.assert_allclose(step.state, batch.state, atol=1e-13)
    np.testing.assert_allclose(step.covariance, batch.covariance, atol=1e-15)
    np.testing.assert_allclose(out.poses[-1], batch.pose, atol=0)


def RunResult_reason(code: int) -> str:  # noqa: N802 - reads as the lookup it is
    return core.RunResult.REASONS[int(code)]


def test_run_records_only_requested_kinds() -> None:
    t, kind, values, fid = _events()
    out = EkfSlam(EkfSlamOptions(association="known")).run(
        t, kind, values, fid, record=[EventKind.SAMPLE]
    )
    assert out.t_ns.shape == (3,)
    np.testing.assert_array_equal(kind[out.event_index], [EventKind.SAMPLE] * 3)


def test_run_rejects_bad_input() -> None:
    f = EkfSlam()
    with pytest.raises(ValueError, match="values"):
        f.run([0, 1], [6, 6], np.zeros((2, 4)))
    with pytest.raises(ValueError, match="non-decreasing"):
        f.run([5, 1], [6, 6], np.zeros((2, 5)))
    with pytest.raises(ValueError, match="EventKind"):
        f.run([0, 1], [6, 99], np.zeros((2, 5)))


def _busy_filter(m: int = 150) -> EkfSlam:
    f = EkfSlam(EkfSlamOptions(association="known"))
    ang = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    x = np.r_[0.0, 0.0, 0.0, np.c_[8 * np.cos(ang), 8 * np.sin(ang)].ravel()]
    f.set_state(x, np.eye(x.size) * 0.01, np.arange(m))
    return f


def _busy_events(count: int, m: int = 150) -> tuple[np.ndarray, ...]:
    k = np.arange(count)
    ang = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    values = np.zeros((count, 5))
    values[:, 0] = 8.0
    values[:, 1] = ang[k % m]
    return k * 1_000_000, np.full(count, int(EventKind.RANGE_BEARING)), values, k % m


def test_run_releases_the_gil() -> None:
    # While one thread is inside run(), this thread keeps running Python: the longest pause
    # between its loop iterations stays far below the duration of the C++ call.
    events = _busy_events(5000)
    t0 = time.perf_counter()
    _busy_filter().run(*events, record=[])
    alone_s = time.perf_counter() - t0
    f = _busy_filter()
    worker = threading.Thread(target=f.run, args=events, kwargs={"record": []})
    last = time.perf_counter()
    longest = 0.0
    worker.start()
    while worker.is_alive():
        now = time.perf_counter()
        longest = max(longest, now - last)
        last = now
    worker.join()
    assert alone_s > 0.05, "the batch must take long enough to tell"
    assert longest < 0.5 * alone_s, (longest, alone_s)


def test_run_in_two_threads_gives_the_single_thread_answer() -> None:
    events = _busy_events(1000)
    reference = _busy_filter().run(*events).poses[-1]
    results: list[np.ndarray] = []

    def work() -> None:
        results.append(_busy_filter().run(*events).poses[-1])

    threads = [threading.Thread(target=work) for _ in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(results) == 2
    for r in results:
        np.testing.assert_array_equal(r, reference)


# --- sub-maps -----------------------------------------------------------------------------


def test_reset_submap_and_set_state_round_trip() -> None:
    f = EkfSlam(EkfSlamOptions(association="known"), pose_covariance=np.eye(3) * 0.01)
    f.predict(1.0, (1.0, 0.0), 0.1)
    f.update_range_bearing([[5.0, 0.3], [6.0, -0.4]], [3, 8])
    state, cov, ids = f.state, f.covariance, f.feature_ids
    f.reset_submap()
    np.testing.assert_array_equal(f.pose, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(f.pose_covariance, np.zeros((3, 3)))
    assert f.feature_ids.size == 0
    f.set_state(state, cov, ids)
    np.testing.assert_array_equal(f.state, state)
    np.testing.assert_allclose(f.covariance, cov, atol=0)
    np.testing.assert_array_equal(f.feature_ids, [3, 8])
    with pytest.raises(ValueError, match="expected vehicle_state_dim"):
        f.set_state(state[:-1], cov[:-1, :-1], ids)
