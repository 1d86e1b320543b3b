"""Post-analysis on a synthetic log whose scores are known by construction."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cslam_hil.analysis import analyze
from cslam_hil.analysis.export import write_g2o, write_tum
from cslam_hil.analysis.mcap_load import load_logs
from cslam_hil.analysis.scoring import align_2d
from cslam_hil.analysis.tracks import Track, cov_norm_m2
from cslam_hil.messages import EstimateOut
from cslam_hil.recording.estimate_record import encode_estimate
from cslam_hil.recording.schemas import location_fix
from cslam_hil.recording.writer import McapRecorder

T0 = 1_781_514_000 * 10**9


def _truth_xy(t_s: np.ndarray) -> np.ndarray:
    # A circle of radius 20 m at 0.05 rad/s (1 m/s).
    return np.stack([20 * np.cos(0.05 * t_s), 20 * np.sin(0.05 * t_s)], axis=1)


def _write_log(path: Path, n: int = 600, cut: bool = False) -> None:
    rec = McapRecorder(
        path,
        chunk_size=4096,
        metadata={"vehicle": "boat1", "origin_lat_deg": "39.56", "origin_lon_deg": "2.63"},
    )
    t_s = np.arange(n) * 0.5
    xy = _truth_xy(t_s)
    for k in range(n):
        utc = T0 + int(t_s[k] * 1e9)
        yaw = 0.05 * t_s[k] + math.pi / 2
        # clsf: 0.3 m east of truth, covariance diag(0.04, 0.01); single: 1.2 m north,
        # covariance diag(0.25, 0.09).
        for label, (dx, dy), (a, c) in (
            ("clsf", (0.3, 0.0), (0.04, 0.01)),
            ("single", (0.0, 1.2), (0.25, 0.09)),
        ):
            # As the daemon records its estimates (protobuf); vehicle and label from the
            # topic and the file's metadata.
            rec.write(
                f"/boat1/estimate/{label}",
                "cslam.Estimate",
                encode_estimate(
                    EstimateOut(
                        time_ns=utc,
                        host_utc_ns=utc,
                        host_mono_ns=utc,
                        pose=(xy[k, 0] + dx, xy[k, 1] + dy, yaw),
                        covariance=(a, 0, 0, 0, c, 0, 0, 0, 0.001),
                        velocity_body_mps=(1.0, 0.0),
                        yaw_rate_radps=0.05,
                        degraded=False,
                        submap=0,
                        trigger_sensor="",
                        trigger_mono_ns=None,
                    )
                ),
                utc,
                message_encoding="protobuf",
            )
        if k % 2 == 0:
            from cslam_hil.runtime.geodesy import LocalTangentPlane

            lat, lon, _ = LocalTangentPlane(39.56, 2.63).to_geodetic(xy[k, 0], xy[k, 1])
            rec.write_view(
                "/boat1/gps/fix",
                "foxglove.LocationFix",
                location_fix(utc, "fix", lat, lon, 0.0, 0.5, 0.5, 1.0),
                utc,
            )
        if k % 100 == 50:
            rec.write_json("/fusion/summary", "cslam.Message", {"t_ns": utc}, utc)
            rec.write_json(
                "/fusion/map",
                "cslam.Message",
                {
                    "t_ns": utc,
                    "features": [{"x_m": 1.0, "y_m": 2.0, "P_xy_m2": [[0.01, 0], [0, 0.01]]}],
                },
                utc,
            )
        rec.maybe_flush(k * 500_000_000)
    if cut:
        rec.flush()
        rec._file.close()  # a crash: no summary, no footer
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * 0.6)])
    else:
        rec.close()


def test_metrics_against_constructed_errors(tmp_path: Path) -> None:
    log = tmp_path / "boat1.mcap"
    _write_log(log)
    truth = {
        "format": "cslam-hil-truth/1",
        "vehicles": {
            "boat1": {
                "t_ns": [T0 + int(t * 1e9) for t in np.arange(0, 300, 0.1)],
                "x_m": list(_truth_xy(np.arange(0, 300, 0.1))[:, 0]),
                "y_m": list(_truth_xy(np.arange(0, 300, 0.1))[:, 1]),
                "yaw_rad": [0.0] * 3000,
            }
        },
        "features": [{"id": 0, "name": "f", "kind": "buoy", "x_m": 1.1, "y_m": 2.0}],
    }
    tf = tmp_path / "truth.json"
    tf.write_text(json.dumps(truth))
    r = analyze([log], tmp_path / "out", truth_file=tf)
    m = r.metrics
    c, s = m["vehicles"]["boat1"]["clsf"], m["vehicles"]["boat1"]["single"]
    # Interpolating the truth circle at 0.1 s spacing costs < 1 mm.
    assert c["ate_rmse_m"] == pytest.approx(0.3, abs=2e-3)
    assert s["ate_rmse_m"] == pytest.approx(1.2, abs=2e-3)
    assert c["ate_aligned_rmse_m"] < 0.01  # a pure offset disappears after alignment
    assert c["mean_cov_norm_m2"] == pytest.approx(0.04)
    assert s["mean_cov_norm_m2"] == pytest.approx(0.25)
    assert m["vehicles"]["boat1"]["ate_ratio_clsf_over_single"] == pytest.approx(0.25, abs=3e-3)
    assert m["vehicles"]["boat1"]["cov_norm_ratio_clsf_over_single"] == pytest.approx(0.16)
    # NEES of a constant 0.3 m east error with var_x 0.04: 0.09 / 0.04 = 2.25.
    assert c["mean_nees"] == pytest.approx(2.25, rel=0.01)
    assert c["rpe_rmse_m"] == pytest.approx(0.0, abs=1e-3)  # constant offset: no relative error
    assert m["fusions"] == 6
    assert m["features"]["estimated"] == 1
    assert m["features"]["rmse_m"] == pytest.approx(0.1, abs=1e-9)
    for f in r.figures:
        assert f.stat().st_size > 10_000, f
    assert {f.name for f in r.figures} >= {
        "tracks.png",
        "error_xy_boat1.png",
        "cov_norm.png",
        "clsf_vs_single.png",
        "nees.png",
    }
    html = r.report_path.read_text()
    assert "ATE CLSF/single" in html
    assert "tracks.png" in html
    tum = (tmp_path / "out" / "tum" / "boat1_clsf.tum").read_text().splitlines()
    assert len(tum) == 600
    assert len(tum[0].split()) == 8


def test_gps_as_truth_uses_the_fixes(tmp_path: Path) -> None:
    log = tmp_path / "boat1.mcap"
    _write_log(log)
    r = analyze([log], tmp_path / "out", gps_as_truth=True, exports=False)
    c = r.metrics["vehicles"]["boat1"]["clsf"]
    # Fixes at 1 s on the circle; linear interpolation between them errs by ~r (1-cos) ~ 6 mm.
    assert c["ate_rmse_m"] == pytest.approx(0.3, abs=0.01)
    assert c["mean_nees"] is None  # no NEES against a reference with its own error
    assert r.metrics["truth"] == "gps"


def test_truncated_log_is_analysed_up_to_the_cut(tmp_path: Path) -> None:
    log = tmp_path / "boat1.mcap"
    _write_log(log, cut=True)
    data = load_logs([log])
    assert data.truncated_files
    n = len(data.tracks[("boat1", "clsf")])
    assert 100 < n < 600
    r = analyze([log], tmp_path / "out", gps_as_truth=True)
    assert r.metrics["truncated"]
    assert r.metrics["vehicles"]["boat1"]["clsf"]["samples"] > 50
    assert (tmp_path / "out" / "figures" / "tracks.png").stat().st_size > 10_000


def test_cov_norm_is_the_largest_eigenvalue() -> None:
    P = np.array([[[2.0, 1.0], [1.0, 2.0]], [[0.5, 0.0], [0.0, 0.1]]])
    assert cov_norm_m2(P) == pytest.approx([3.0, 0.5])


def test_align_2d_recovers_a_rigid_motion() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(50, 2)) * 10
    th = 0.7
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    dst = src @ R.T + np.array([3.0, -4.0])
    R_est, t_est = align_2d(src, dst)
    assert R_est == pytest.approx(R, abs=1e-12)
    assert t_est == pytest.approx([3.0, -4.0], abs=1e-12)


def test_exports_tum_and_g2o(tmp_path: Path) -> None:
    t = np.arange(0, 20) * 1_000_000_000
    xy = np.stack([np.arange(20) * 1.0, np.zeros(20)], axis=1)
    tr = Track("b", "clsf", t.astype(np.int64), xy, np.zeros(20), np.zeros((20, 2, 2)))
    assert write_tum(tr, tmp_path / "a.tum") == 20
    line = (tmp_path / "a.tum").read_text().splitlines()[3].split()
    assert [float(v) for v in line] == [3.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    nv, ne = write_g2o(tr, tmp_path / "a.g2o", keyframe_distance_m=2.0)
    lines = (tmp_path / "a.g2o").read_text().splitlines()
    assert nv == 10
    assert ne == 9
    e = lines[nv].split()
    assert e[0] == "EDGE_SE2"
    assert [float(v) for v in e[3:6]] == [2.0, 0.0, 0.0]
    assert float(e[6]) == pytest.approx(1 / (0.02 * 2.0) ** 2)


def test_json_fixes_of_older_recordings_are_still_read(tmp_path: Path) -> None:
    # Before the views were Foxglove's protobuf messages a daemon wrote them as JSON under
    # a JSON schema: such a file, written with the mcap package's own writer, reads the same
    # as a protobuf one (the same fix at the same epoch, in ENU from the same origin).
    import json

    from mcap.writer import Writer

    from cslam_hil.runtime.geodesy import LocalTangentPlane

    lat, lon, _ = LocalTangentPlane(39.56, 2.63).to_geodetic(30.0, -40.0)
    epoch = 1_700_000_000_250_000_000
    doc = {
        "timestamp": {"sec": epoch // 10**9, "nsec": epoch % 10**9},
        "frame_id": "gps",
        "latitude": lat,
        "longitude": lon,
        "altitude": 0.0,
        "position_covariance": [0.25, 0, 0, 0, 0.25, 0, 0, 0, 1.0],
        "position_covariance_type": 2,
    }
    old, new = tmp_path / "old.mcap", tmp_path / "new.mcap"
    with old.open("wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("cslam", {"origin_lat_deg": "39.56", "origin_lon_deg": "2.63"})
        sid = w.register_schema("foxglove.LocationFix", "jsonschema", b"{}")
        cid = w.register_channel("/gps/gps", "json", sid)
        w.add_message(cid, epoch + 10**8, json.dumps(doc).encode(), epoch + 10**8)
        w.finish()
    rec = McapRecorder(new, metadata={"origin_lat_deg": "39.56", "origin_lon_deg": "2.63"})
    view = location_fix(epoch, "gps", lat, lon, 0.0, 0.5, 0.5, 1.0)
    rec.write_view("/gps/gps", "foxglove.LocationFix", view, epoch + 10**8)
    rec.close()
    fixes = [next(iter(load_logs([p]).gps.values())) for p in (old, new)]
    for f in fixes:
        assert f.t_ns.tolist() == [epoch]  # the fix's epoch, not its arrival
        assert f.xy_m[0] == pytest.approx([30.0, -40.0], abs=1e-6)
        assert f.sigma_m.tolist() == [0.5]
