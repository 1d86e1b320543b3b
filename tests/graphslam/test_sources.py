"""Laser log sources: every CARMEN message kind by hand, bad lines reported by number (and
fuzzed), the shared ACES log against its relations' timestamps."""

from __future__ import annotations

import bz2
import gzip
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cslam_hil.graphslam import LaserLog, open_laser_log, read_carmen

STAMP = "nohost 0.5"


def _flaser(
    ranges: list[float], laser: tuple[float, ...], odom: tuple[float, ...], t: float
) -> str:
    vals = " ".join(f"{r}" for r in ranges)
    pose = " ".join(f"{v}" for v in (*laser, *odom))
    return f"FLASER {len(ranges)} {vals} {pose} {t} {STAMP}"


def _raw(kind: str, ranges: list[float], t: float, remissions: list[float] | None = None) -> str:
    rem = remissions or []
    return (
        f"{kind} 0 -1.0 2.0 0.5 10.0 0.01 0 {len(ranges)} {' '.join(map(str, ranges))} "
        f"{len(rem)} {' '.join(map(str, rem))} {t} {STAMP}"
    ).replace("  ", " ")


def _write(tmp_path: Path, lines: list[str], name: str = "log.clf") -> Path:
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_flaser_geometry_offset_and_no_returns(tmp_path: Path) -> None:
    # Laser 0.2 m ahead of a robot at (1, 2) facing +y: laser at (1, 2.2), same heading.
    odom = (1.0, 2.0, math.pi / 2)
    laser = (1.0, 2.2, math.pi / 2)
    ranges = [1.0] * 179 + [81.83]
    log = read_carmen(_write(tmp_path, [_flaser(ranges, laser, odom, 10.25)]))
    assert log.issues == []
    assert log.format == "carmen"
    (r,) = log.records
    assert r.t_s == 10.25
    assert r.odom_pose == odom
    np.testing.assert_allclose(r.laser_offset, (0.2, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(r.laser_pose, laser, atol=1e-12)
    # 180 beams: CARMEN's one-degree steps from -90 deg (179 deg covered, last beam dropped).
    assert r.angle_min_rad == pytest.approx(-math.pi / 2)
    assert r.angle_increment_rad == pytest.approx(math.radians(1.0))
    # The log's largest reading is its no-return value.
    assert r.max_range_m == 81.83
    assert np.isnan(r.ranges_m[-1])
    assert np.all(r.ranges_m[:-1] == 1.0)
    assert r.points_m().shape == (179, 2)
    np.testing.assert_allclose(r.points_m()[0], (0.0, -1.0), atol=1e-12)


@pytest.mark.parametrize(("n", "fov_deg"), [(181, 180.0), (361, 180.0), (360, 179.5), (91, 180.0)])
def test_flaser_beam_counts(tmp_path: Path, n: int, fov_deg: float) -> None:
    line = _flaser([2.0] * n, (0, 0, 0), (0, 0, 0), 1.0)
    (r,) = read_carmen(_write(tmp_path, [line]), max_range_m=50.0).records
    assert r.angle_min_rad == pytest.approx(-math.pi / 2)
    assert r.angle_increment_rad * (n - 1) == pytest.approx(math.radians(fov_deg))
    assert r.max_range_m == 50.0
    assert np.all(r.ranges_m == 2.0)


def test_robotlaser_carries_its_config_and_poses(tmp_path: Path) -> None:
    line = (
        "ROBOTLASER1 0 -1.5 3.0 0.75 8.0 0.01 1 5 1.0 2.0 8.0 9.5 -1.0 5 1 2 3 4 5 "
        "3.0 4.0 0.5 2.9 4.0 0.5 0.1 0.0 0.0 0.0 0.0 42.0 nohost 1.0"
    )
    log = read_carmen(_write(tmp_path, ["# comment", "", line]))
    assert log.issues == []
    (r,) = log.records
    assert (r.t_s, r.angle_min_rad, r.angle_increment_rad, r.max_range_m) == (42.0, -1.5, 0.75, 8.0)
    assert r.odom_pose == (2.9, 4.0, 0.5)
    # The laser 0.1 m east of a robot heading 0.5 rad: (0.1 cos 0.5, -0.1 sin 0.5) in its frame.
    np.testing.assert_allclose(
        r.laser_offset, (0.1 * math.cos(0.5), -0.1 * math.sin(0.5), 0.0), atol=1e-12
    )
    np.testing.assert_allclose(r.laser_pose, (3.0, 4.0, 0.5), atol=1e-12)
    # Readings at or above the max range, and negative ones, are no-returns.
    assert np.isnan(r.ranges_m[[2, 3, 4]]).all()
    assert list(r.ranges_m[:2]) == [1.0, 2.0]


def test_rawlaser_interpolates_odometry_and_uses_the_mount_params(tmp_path: Path) -> None:
    lines = [
        "PARAM robot_frontlaser_offset 0.3 nohost 0",
        "ODOM 0.0 0.0 3.0 0 0 0 10.0 nohost 0",
        "ODOM 1.0 2.0 -3.0 0 0 0 11.0 nohost 1",
        _raw("RAWLASER1", [1.0, 2.0, 3.0], 10.25),
        _raw("RAWLASER1", [1.0], 12.0),  # after the last odometry: skipped with an issue
        _raw("RAWLASER2", [1.0], 10.5),  # another laser: not laser 1
    ]
    log = read_carmen(_write(tmp_path, lines))
    (r,) = log.records
    # Theta goes from 3.0 to -3.0 the short way (through pi): a quarter of 2pi - 6.
    dtheta = 2 * math.pi - 6.0
    np.testing.assert_allclose(
        r.odom_pose, (0.25, 0.5, math.remainder(3.0 + 0.25 * dtheta, math.tau)), atol=1e-12
    )
    assert r.laser_offset == (0.3, 0.0, 0.0)
    assert (r.angle_min_rad, r.angle_increment_rad, r.max_range_m) == (-1.0, 0.5, 10.0)
    assert [i.line_no for i in log.issues] == [5]
    assert "no odometry" in log.issues[0].message
    assert log.unused == {"PARAM": 1, "RAWLASER2": 1}


def test_scans_with_a_pose_win_over_raw_duplicates(tmp_path: Path) -> None:
    lines = [
        "ODOM 0 0 0 0 0 0 1.0 nohost 0",
        "ODOM 1 0 0 0 0 0 3.0 nohost 0",
        _raw("RAWLASER1", [1.0], 2.0),
        _flaser([1.0, 2.0], (0.5, 0, 0), (0.5, 0, 0), 2.0),
    ]
    log = read_carmen(_write(tmp_path, lines))
    assert len(log.records) == 1
    assert log.records[0].ranges_m.shape == (2,)
    assert log.unused == {"RAWLASER1": 1, "ODOM": 2}


@pytest.mark.parametrize("opener", [bz2.open, gzip.open])
def test_compressed_logs_and_a_cut_file(tmp_path: Path, opener: Any) -> None:
    # Varied text over several bzip2 blocks (100 kB at level 1; a cut block is lost whole).
    rng = np.random.default_rng(1)
    n = 1000
    lines = [_flaser(list(rng.uniform(0.1, 80, 60).round(2)), (0, 0, 0), (0, 0, 0), float(t))
             for t in range(n)]  # fmt: skip
    text = ("\n".join(lines) + "\n").encode()
    path = tmp_path / "log.clf.z"
    with opener(path, "wb", compresslevel=1) as f:
        f.write(text)
    assert len(open_laser_log(path).records) == n
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) * 2 // 3])
    log = read_carmen(path)
    assert 0 < len(log.records) < n
    assert "ends early" in log.issues[-1].message
    assert [r.t_s for r in log.records] == [float(t) for t in range(len(log.records))]


def test_malformed_lines_are_reported_by_number_and_skipped(tmp_path: Path) -> None:
    good = _flaser([1.0, 2.0], (0, 0, 0), (0, 0, 0), 1.0)
    lines = [
        good,
        "FLASER 3 1.0 2.0 0 0 0 0 0 0 2.0 nohost 0",  # 3 readings announced, 2 given
        "FLASER 2 1.0 x 0 0 0 0 0 0 3.0 nohost 0",  # not a number
        "FLASER -1 0 0 0 0 0 0 4.0 nohost 0",  # negative count
        "ODOM 1 2 nan 0 0 0 5.0 nohost 0",  # non-finite pose
        "ROBOTLASER1 0 0 3 0.1 8 0.01 0 2 1 1 0",  # cut short
        "garbage \x00\x01 line",
        good.replace(" 1.0 nohost", " 6.0 nohost"),
    ]
    log = read_carmen(_write(tmp_path, lines))
    assert [r.t_s for r in log.records] == [1.0, 6.0]
    assert [i.line_no for i in log.issues] == [2, 3, 4, 5, 6, 7]
    messages = [i.message for i in log.issues]
    assert "expected 14 fields" in messages[0]
    assert "'x' is not a number" in messages[1]
    assert "negative" in messages[2]
    assert "not finite" in messages[3]
    assert log.issues[1].text.startswith("FLASER 2 1.0 x")


_VALID = [
    _flaser([1.0, 2.5, 81.83], (0.1, 0.2, 0.3), (0.0, 0.2, 0.3), 5.0),
    "ODOM 0.0 0.0 0.0 0.1 0.0 0.0 4.0 nohost 0",
    "ODOM 1.0 0.0 0.1 0.1 0.0 0.0 6.0 nohost 0",
    _raw("RAWLASER1", [1.0, 2.0, 3.0], 5.0, [0.5, 0.5, 0.5]),
    "ROBOTLASER1 0 -1.5 3.0 0.75 8.0 0.01 1 2 1.0 2.0 0 3.0 4.0 0.5 2.9 4.0 0.5 0 0 0 0 0 "
    "42.0 nohost 1.0",
    "PARAM robot_frontlaser_offset 0.0 nohost 0",
]


@st.composite
def _mutated_log(draw: st.DrawFn) -> list[str]:
    lines = draw(st.lists(st.sampled_from(_VALID), min_size=1, max_size=8))
    out = []
    for line in lines:
        toks = line.split(" ")
        op = draw(st.sampled_from(["keep", "drop", "replace", "insert", "truncate"]))
        k = draw(st.integers(0, len(toks) - 1))
        junk = draw(st.sampled_from(["", "x", "-1", "1e999", "nan", "999999999", "0", "#", "\t"]))
        if op == "drop":
            del toks[k]
        elif op == "replace":
            toks[k] = junk
        elif op == "insert":
            toks.insert(k, junk)
        elif op == "truncate":
            toks = toks[:k]
        out.append(" ".join(toks))
    return out


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(lines=_mutated_log())
def test_fuzzed_logs_never_crash(tmp_path: Path, lines: list[str]) -> None:
    path = _write(tmp_path, lines, "fuzz.clf")
    log = read_carmen(path)
    assert isinstance(log, LaserLog)
    assert all(1 <= i.line_no <= len(lines) for i in log.issues)
    for r in log.records:
        assert all(math.isfinite(v) for v in (*r.odom_pose, *r.laser_offset, r.t_s))
        ok = np.isfinite(r.ranges_m)
        assert np.all(r.ranges_m[ok] > 0)
        assert np.all(r.ranges_m[ok] < r.max_range_m)
    assert [r.t_s for r in log.records] == sorted(r.t_s for r in log.records)


def test_aces_scans_sit_at_the_relations_times(shared_data: Path, aces_log: LaserLog) -> None:
    folder = shared_data / "carmen_laser_logs"
    log = aces_log
    assert len(log.records) == 7374
    assert log.issues == []
    assert log.unused == {"PARAM": 4, "ODOM": 7375}
    r = log.records[0]
    assert r.ranges_m.shape == (180,)
    assert r.max_range_m == 50.0
    assert r.t_s == 70.2899  # the IPC timestamp (the logger's starts at 0)
    assert log.duration_s == pytest.approx(1365.5201, abs=1e-4)
    times = np.array([r.t_s for r in log.records])
    rel = np.loadtxt(folder / "aces.relations")[:, :2].reshape(-1)
    # Every relation time is a scan time: the relations quote the IPC clock.
    assert np.abs(times[np.searchsorted(times, rel).clip(0, times.size - 1)] - rel).max() < 1e-9
