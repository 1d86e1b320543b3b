"""The simulator: geometry, trajectories, sensor statistics and determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cslam_hil.sim import (
    LocalTangentPlane,
    ScenarioOptions,
    around_barge,
    build_scenario,
    harbour_world,
)


def test_local_tangent_plane_round_trip_and_scale() -> None:
    ltp = LocalTangentPlane(39.561, 2.629, 49.6)
    lat, lon, alt = ltp.to_geodetic(123.4, -56.7, 1.5)
    assert ltp.to_enu(lat, lon, alt) == pytest.approx([123.4, -56.7, 1.5], abs=1e-6)
    # One minute of latitude is ~1849 m at 39.56 N on WGS-84 (meridian radius of curvature).
    north = ltp.to_enu(39.561 + 1 / 60, 2.629, 49.6)[1]
    assert north == pytest.approx(1849.6, abs=1.0)


def test_barge_corners_and_raycast_distances() -> None:
    w = harbour_world(None)
    corners = w.barge.corners_enu_m()
    assert corners.shape == (4, 2)
    sides = np.hypot(*(np.roll(corners, -1, axis=0) - corners).T)
    assert sorted(np.round(sides, 9)) == [10.0, 10.0, 30.0, 30.0]
    # A ray from far east of the barge along its long axis hits the east end at 15 m + 20 m.
    c, s = math.cos(w.barge.yaw_rad), math.sin(w.barge.yaw_rad)
    origin = np.array([35.0 * c, 35.0 * s])
    r = w.raycast(origin, np.array([w.barge.yaw_rad + math.pi]), 50.0)
    assert r[0] == pytest.approx(20.0, abs=1e-9)
    # Out of range: nothing.
    assert np.isinf(w.raycast(origin, np.array([w.barge.yaw_rad + math.pi]), 19.0)[0])
    # A buoy (circle) seen head-on: range to centre minus its radius.
    buoy = next(c for c in w.circles if c.kind == "buoy")
    o = np.array([buoy.center_enu_m[0] + 5.0, buoy.center_enu_m[1]])
    assert w.raycast(o, np.array([math.pi]), 30.0)[0] == pytest.approx(5.0 - buoy.radius_m)


def test_features_are_corners_safety_boat_and_buoys() -> None:
    feats = harbour_world(None).features()
    kinds = [f.kind for f in feats]
    assert kinds.count("barge_corner") == 4
    assert kinds.count("safety_boat") == 1
    assert kinds.count("buoy") == 5
    assert harbour_world(None, clutter=True).features()[-1].kind == "pile"


@pytest.fixture(scope="module")
def scenario():  # type: ignore[no-untyped-def]
    return build_scenario(ScenarioOptions(n_vehicles=2, duration_s=120.0, seed=7))


def test_trajectory_follows_loop_without_hitting_anything(scenario) -> None:  # type: ignore[no-untyped-def]
    w = scenario.world
    for v in scenario.vehicles:
        tr = v.truth
        speed = np.hypot(tr.u_mps, tr.v_mps)
        assert 1.2 < float(np.mean(speed)) < 1.8
        assert float(np.max(np.abs(tr.r_radps))) <= math.radians(12.0) + 1e-9
        for k in range(0, len(tr), 50):
            p = np.array([tr.x_m[k], tr.y_m[k]])
            assert not w.barge.contains(p, margin_m=2.0)
            for c in w.circles:
                assert (
                    math.hypot(p[0] - c.center_enu_m[0], p[1] - c.center_enu_m[1])
                    > c.radius_m + 1.0
                )
        # The boat stays near its path (cross-track error of LOS guidance with a current).
        d = [
            np.linalg.norm(
                v.path.point_at(v.path.project(np.array([tr.x_m[k], tr.y_m[k]])))
                - np.array([tr.x_m[k], tr.y_m[k]])
            )
            for k in range(1000, len(tr), 100)
        ]
        assert max(d) < 3.0


def test_sensor_rates_and_noise(scenario) -> None:  # type: ignore[no-untyped-def]
    v = scenario.vehicles[0]
    d = scenario.options.duration_s
    assert len(v.gps) == pytest.approx(d * 1.0 + 1, abs=1)
    assert len(v.dvl) == pytest.approx(d * 5.0, abs=2)
    assert len(v.fog) == pytest.approx(d * 100.0, rel=0.01)  # a few frames dropped
    assert len(v.laser) == pytest.approx(d * 5.0, abs=2)
    # GPS error: near zero mean over the run, std about sqrt(white^2 + bias^2) or less.
    err = [
        math.hypot(
            g.east_m - v.truth.x_m[v.truth.index_at(g.t_ns)],
            g.north_m - v.truth.y_m[v.truth.index_at(g.t_ns)],
        )
        for g in v.gps
    ]
    assert 0.01 < float(np.sqrt(np.mean(np.square(err)))) < 0.2  # RTK fixed
    # FOG: integrated rate minus true yaw change is the bias + Earth rate over the run.
    t = np.array([f.t_ns for f in v.fog]) * 1e-9
    rz = np.array([f.rate_radps[2] for f in v.fog])
    idx = [v.truth.index_at(f.t_ns) for f in v.fog]
    resid = rz - v.truth.r_radps[idx]
    earth = 7.2921150e-5 * math.sin(math.radians(39.56))
    assert float(np.mean(resid)) == pytest.approx(earth, abs=1e-5)
    assert t[-1] > d - 1
    # Laser: boats circling the barge see it in nearly every scan.
    seen = [np.count_nonzero(s.ranges_m > 0) for s in v.laser]
    assert float(np.mean(np.array(seen) > 20)) > 0.9


def test_scenario_is_deterministic_per_seed() -> None:
    a = build_scenario(ScenarioOptions(n_vehicles=2, duration_s=20.0, seed=3))
    b = build_scenario(ScenarioOptions(n_vehicles=2, duration_s=20.0, seed=3))
    c = build_scenario(ScenarioOptions(n_vehicles=2, duration_s=20.0, seed=4))
    for va, vb, vc in zip(a.vehicles, b.vehicles, c.vehicles, strict=True):
        assert np.array_equal(va.truth.x_m, vb.truth.x_m)
        assert [g.lat_deg for g in va.gps] == [g.lat_deg for g in vb.gps]
        assert all(
            np.array_equal(x.ranges_m, y.ranges_m) for x, y in zip(va.laser, vb.laser, strict=True)
        )
        assert [g.lat_deg for g in va.gps] != [g.lat_deg for g in vc.gps]


def test_around_barge_loop_clears_barge() -> None:
    w = harbour_world(None)
    loop = around_barge(w, 9.0)
    assert loop.closed
    for p in loop.waypoints_enu_m:
        assert not w.barge.contains(p, margin_m=8.0)
