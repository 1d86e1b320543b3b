"""Laser logs for graph SLAM: one record type for CARMEN text logs and the daemon's MCAP logs.

A :class:`LaserRecord` is one planar scan with the odometry pose of the robot at the scan
and the laser's mount in the robot frame. Ranges are float64 metres with NaN where the
scanner saw nothing: readings at or above the scanner's maximum range, non-positive and
non-finite readings are no-returns (the convention of :class:`cslam_hil.messages.LaserScan`).
Times are float seconds on the log's own clock, because that is what relation files for the
Kümmerle et al. (2009) metric quote (CARMEN: the IPC timestamp; MCAP: UTC).

CARMEN (``read_carmen``), as the CARMEN logger and the Freiburg SLAM benchmark write it, one
message per line, every message ending ``ipc_timestamp hostname logger_timestamp``:

- ``ODOM x y theta tv rv accel``
- ``FLASER n r_1..r_n x y theta odom_x odom_y odom_theta`` (``RLASER`` the same, laser 2):
  the laser pose and the robot's odometry pose; the beams' geometry is not written, so it is
  CARMEN's guess from the beam count (start -90 deg; 181/361 beams over 180 deg, 180/360
  beams one step less, 401/400 beams over 100 deg; any other count over 180 deg), and the
  maximum range is the largest reading of the log (the loggers write a no-return as the
  scanner's maximum: 81.83 m for a SICK LMS, 50 m in the ACES log), unless given.
- ``RAWLASERk type start_angle fov resolution max_range accuracy remission_mode n r_1..r_n
  m e_1..e_m`` (k = 1..4): no pose; the robot pose is ODOM interpolated at the scan time and
  the mount comes from the ``robot_frontlaser_*`` / ``robot_rearlaser_*`` PARAMs.
- ``ROBOTLASERk`` (k = 1, 2): RAWLASER's fields, then ``laser_x laser_y laser_theta robot_x
  robot_y robot_theta tv rv forward_safety_dist side_safety_dist turn_axis``.

A log may carry the same scans twice (CARMEN's logger writes both RAWLASER1 and
ROBOTLASER1): per laser, the kind with a pose is used (ROBOTLASER, then FLASER/RLASER) and
RAWLASER only when there is neither; the unused lines are counted in ``LaserLog.unused``.
Malformed lines are reported with their line number and skipped; a truncated compressed
file keeps every line before the cut.
"""

from __future__ import annotations

import bz2
import gzip
import io
import math
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from cslam_hil.core import se2

__all__ = [
    "LaserLog",
    "LaserRecord",
    "LineIssue",
    "LogFormat",
    "open_laser_log",
    "read_carmen",
    "read_mcap_laser",
]

FloatArray = npt.NDArray[np.float64]
Pose2 = tuple[float, float, float]
LogFormat = Literal["auto", "carmen", "mcap"]

_ISSUE_TEXT_CHARS = 160  # a malformed line is quoted up to this many characters


@dataclass(frozen=True, slots=True, eq=False)
class LaserRecord:
    """One planar scan and the odometry pose it was taken at.

    Beam ``i`` points at ``angle_min_rad + i * angle_increment_rad`` (counter-clockwise, laser
    frame x forward, y left). ``odom_pose`` is the robot's ``(x_m, y_m, theta_rad)`` in the
    odometry frame at ``t_s``; ``laser_offset`` the laser's pose in the robot frame, so the
    laser's odometry pose is ``odom_pose (+) laser_offset``.
    """

    t_s: float
    ranges_m: FloatArray
    angle_min_rad: float
    angle_increment_rad: float
    max_range_m: float
    odom_pose: Pose2
    laser_offset: Pose2 = (0.0, 0.0, 0.0)

    @property
    def angles_rad(self) -> FloatArray:
        n = self.ranges_m.shape[0]
        return self.angle_min_rad + self.angle_increment_rad * np.arange(n, dtype=np.float64)

    @property
    def laser_pose(self) -> Pose2:
        """The laser's pose in the odometry frame, ``odom_pose (+) laser_offset``."""
        return _compose(self.odom_pose, self.laser_offset)

    def points_m(self) -> FloatArray:
        """The returns as ``(N, 2)`` points in the laser frame (no-returns left out)."""
        ok = np.isfinite(self.ranges_m)
        r, a = self.ranges_m[ok], self.angles_rad[ok]
        return np.column_stack([r * np.cos(a), r * np.sin(a)])


@dataclass(frozen=True, slots=True)
class LineIssue:
    """A line (1-based) that was skipped, the start of its text, and why."""

    line_no: int
    text: str
    message: str


@dataclass(frozen=True)
class LaserLog:
    """The scans of one log in time order, and what could not be read."""

    records: list[LaserRecord]
    issues: list[LineIssue]
    source: Path
    format: Literal["carmen", "mcap"]
    unused: dict[str, int] = field(default_factory=dict)
    """Well-formed messages not turned into records, by kind (PARAM, duplicate scans...)."""

    @property
    def duration_s(self) -> float:
        """Time from the first scan to the last (0 with fewer than two)."""
        if len(self.records) < 2:
            return 0.0
        return self.records[-1].t_s - self.records[0].t_s


def _compose(a: Pose2, b: Pose2) -> Pose2:
    x, y, th = se2.compose(a, b).tolist()
    return (x, y, th)


def _between(a: Pose2, b: Pose2) -> Pose2:
    """``a^-1 (+) b``: b seen from a."""
    x, y, th = se2.between(a, b).tolist()
    return (x, y, th)


def _no_returns_to_nan(ranges: FloatArray, max_range_m: float) -> FloatArray:
    out = ranges.astype(np.float64, copy=True)
    with np.errstate(invalid="ignore"):
        out[~np.isfinite(out) | (out <= 0.0) | (out >= max_range_m)] = np.nan
    return out


# ---------------------------------------------------------------------------- CARMEN


class _BadLineError(ValueError):
    """One line cannot be read: becomes a LineIssue."""


def _num(tok: str, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise _BadLineError(f"{what}: {tok!r} is not a number") from None
    if not math.isfinite(v):
        raise _BadLineError(f"{what}: {tok!r} is not finite")
    return v


def _count(tok: str, what: str) -> int:
    try:
        v = int(tok)
    except ValueError:
        raise _BadLineError(f"{what}: {tok!r} is not an integer") from None
    if v < 0:
        raise _BadLineError(f"{what}: {v} is negative")
    return v


def _ranges(toks: list[str]) -> FloatArray:
    try:
        return np.array(toks, dtype=np.float64)
    except ValueError:
        bad = next(t for t in toks if not _is_float(t))
        raise _BadLineError(f"range reading {bad!r} is not a number") from None


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _pose(toks: list[str], what: str) -> Pose2:
    return (_num(toks[0], what + " x"), _num(toks[1], what + " y"), _num(toks[2], what + " theta"))


def _need(toks: list[str], n: int, layout: str) -> None:
    if len(toks) != n:
        raise _BadLineError(f"expected {n} fields ({layout}), got {len(toks)}")


_STAMP_FIELDS = 3  # ipc_timestamp hostname logger_timestamp


def _stamp(toks: list[str]) -> float:
    """The IPC timestamp (relation files quote it; the logger's one starts at zero)."""
    return _num(toks[-3], "ipc_timestamp")


# CARMEN's beam geometry for FLASER/RLASER, which do not write it: (field of view, step).
_GUESSED_FOV_DEG = {181: 180.0, 180: 179.0, 361: 180.0, 360: 179.5, 401: 100.0, 400: 99.75}


def _guessed_geometry(n: int) -> tuple[float, float]:
    """``(angle_min, increment)`` of an old-format scan of ``n`` beams."""
    fov = math.radians(_GUESSED_FOV_DEG.get(n, 180.0))
    step = fov / (n - 1) if n > 1 else 0.0
    # CARMEN starts every old-format scan at -90 deg; the 100-degree modes are centred.
    start = -0.5 * fov if n in (400, 401) else -0.5 * math.pi
    return start, step


@dataclass
class _Scan:
    """A parsed laser line before the log-wide choices (which kind, FLASER's max range)."""

    line_no: int
    kind: str  # "robot", "old", "raw"
    laser: int
    t_s: float
    ranges: FloatArray
    angle_min: float
    step: float
    max_range: float | None
    odom: Pose2 | None
    offset: Pose2 | None


_OLD_LASER = {"FLASER": 1, "RLASER": 2}
_RAW_LASER = {f"RAWLASER{k}": k for k in range(1, 5)}
_ROBOT_LASER = {"ROBOTLASER1": 1, "ROBOTLASER2": 2}
_IGNORED_KINDS = frozenset({"PARAM", "SYNC", "TRUEPOS", "NMEA-GGA", "NMEA-RMC", "GPSNMEA"})


def _parse_old(toks: list[str], laser: int, line_no: int) -> _Scan:
    if len(toks) < 2:
        raise _BadLineError("missing the number of readings")
    n = _count(toks[1], "num_readings")
    layout = "name n ranges x y theta odom_x odom_y odom_theta ipc_time host logger_time"
    _need(toks, 2 + n + 6 + _STAMP_FIELDS, layout)
    ranges = _ranges(toks[2 : 2 + n])
    laser_pose = _pose(toks[2 + n : 5 + n], "laser pose")
    odom = _pose(toks[5 + n : 8 + n], "odometry pose")
    start, step = _guessed_geometry(n)
    return _Scan(
        line_no, "old", laser, _stamp(toks), ranges, start, step, None, odom,
        _between(odom, laser_pose),
    )  # fmt: skip


def _parse_config(toks: list[str]) -> tuple[float, float, float, int, FloatArray, int]:
    """RAWLASER/ROBOTLASER head: ``(start, step, max_range, n, ranges, index after)``."""
    if len(toks) < 9:
        raise _BadLineError("expected type start_angle fov resolution max_range accuracy mode n")
    start = _num(toks[2], "start_angle")
    fov = _num(toks[3], "field of view")
    step = _num(toks[4], "angular resolution")
    max_range = _num(toks[5], "maximum range")
    _num(toks[6], "accuracy")
    n = _count(toks[8], "num_readings")
    if max_range <= 0.0:
        raise _BadLineError(f"maximum range {max_range} is not positive")
    if n > 1 and step == 0.0:
        raise _BadLineError("angular resolution is zero")
    if fov < 0.0:
        raise _BadLineError(f"field of view {fov} is negative")
    if len(toks) < 10 + n:
        raise _BadLineError(f"{n} readings announced, {max(len(toks) - 9, 0)} fields follow")
    ranges = _ranges(toks[9 : 9 + n])
    m = _count(toks[9 + n], "num_remissions")
    after = 10 + n + m
    if len(toks) < after:
        raise _BadLineError(f"{m} remissions announced, {len(toks) - 10 - n} fields follow")
    for t in toks[10 + n : after]:
        _num(t, "remission")
    return start, step, max_range, n, ranges, after


def _parse_raw(toks: list[str], laser: int, line_no: int) -> _Scan:
    start, step, max_range, _n, ranges, after = _parse_config(toks)
    _need(toks, after + _STAMP_FIELDS, "RAWLASER fields then ipc_time host logger_time")
    return _Scan(line_no, "raw", laser, _stamp(toks), ranges, start, step, max_range, None, None)


def _parse_robot(toks: list[str], laser: int, line_no: int) -> _Scan:
    start, step, max_range, _n, ranges, after = _parse_config(toks)
    _need(toks, after + 11 + _STAMP_FIELDS, "RAWLASER fields, laser and robot pose, 5 more")
    laser_pose = _pose(toks[after : after + 3], "laser pose")
    robot = _pose(toks[after + 3 : after + 6], "robot pose")
    for t in toks[after + 6 : after + 11]:
        _num(t, "velocity or safety field")
    return _Scan(
        line_no, "robot", laser, _stamp(toks), ranges, start, step, max_range, robot,
        _between(robot, laser_pose),
    )  # fmt: skip


def _parse_odom(toks: list[str]) -> tuple[float, Pose2]:
    _need(toks, 7 + _STAMP_FIELDS, "ODOM x y theta tv rv accel ipc_time host logger_time")
    pose = _pose(toks[1:4], "odometry")
    for t in toks[4:7]:
        _num(t, "velocity")
    return _stamp(toks), pose


def _carmen_lines(path: Path) -> Iterator[tuple[int, str | None, str | None]]:
    """``(line_no, text, None)`` per line; ``(line_no, None, error)`` once if the file is cut."""
    with path.open("rb") as raw:
        magic = raw.read(3)
    opener: Callable[[Path], io.BufferedIOBase]
    if magic[:3] == b"BZh":
        opener = bz2.BZ2File
    elif magic[:2] == b"\x1f\x8b":
        opener = gzip.GzipFile
    else:

        def opener(p: Path) -> io.BufferedIOBase:
            return p.open("rb")

    line_no = 0
    with opener(path) as stream:
        try:
            # Binary lines, decoded one by one: a cut stream loses only the line it cuts.
            for line_no, raw_line in enumerate(stream, start=1):
                yield line_no, raw_line.decode("utf-8", errors="replace"), None
        except (EOFError, OSError) as exc:
            yield line_no + 1, None, f"file ends early ({exc}); the lines before are kept"


def _offset_params(params: dict[str, str], laser: int) -> Pose2:
    """A RAWLASER's mount from CARMEN's robot parameters (front laser 1, rear laser 2)."""
    name = {1: "frontlaser", 2: "rearlaser"}.get(laser)
    if name is None:
        return (0.0, 0.0, 0.0)
    vals = []
    for suffix in ("offset", "side_offset", "angular_offset"):
        try:
            v = float(params.get(f"robot_{name}_{suffix}", "0"))
        except ValueError:
            v = 0.0
        vals.append(v if math.isfinite(v) else 0.0)
    return (vals[0], vals[1], vals[2])


def _interpolate_odometry(t: FloatArray, odo_t: FloatArray, odo: FloatArray) -> FloatArray:
    """Poses at times ``t`` (inside ``odo_t``'s span), linear in x, y and unwrapped theta."""
    theta = np.unwrap(odo[:, 2])
    out = np.column_stack(
        [np.interp(t, odo_t, odo[:, 0]), np.interp(t, odo_t, odo[:, 1]), np.interp(t, odo_t, theta)]
    )
    out[:, 2] = se2.wrap_angle(out[:, 2])
    return out


def read_carmen(path: str | Path, *, laser: int = 1, max_range_m: float | None = None) -> LaserLog:
    """Read the scans of laser ``laser`` (1 front, 2 rear, 3 and 4 RAWLASER only) from a plain,
    bzip2 or gzip CARMEN log (the compression is told by the file's first bytes).

    ``max_range_m`` overrides the maximum range of old-format lines (FLASER/RLASER), which do
    not carry one. Raises OSError when the file cannot be opened; everything wrong inside it
    is a :class:`LineIssue`.
    """
    if laser not in (1, 2, 3, 4):
        raise ValueError(f"laser must be 1, 2, 3 or 4, got {laser}")
    if max_range_m is not None and not (max_range_m > 0.0):
        raise ValueError(f"max_range_m must be > 0, got {max_range_m}")
    p = Path(path)
    issues: list[LineIssue] = []
    unused: Counter[str] = Counter()
    params: dict[str, str] = {}
    scans: list[_Scan] = []
    odom_t: list[float] = []
    odom_pose: list[Pose2] = []
    for line_no, line, error in _carmen_lines(p):
        if line is None:
            issues.append(LineIssue(line_no, "", error or "unreadable"))
            break
        toks = line.split()
        if not toks or toks[0].startswith("#"):
            continue
        kind = toks[0]
        try:
            if kind == "ODOM":
                t, pose = _parse_odom(toks)
                odom_t.append(t)
                odom_pose.append(pose)
            elif kind in _OLD_LASER:
                scans.append(_parse_old(toks, _OLD_LASER[kind], line_no))
            elif kind in _RAW_LASER:
                scans.append(_parse_raw(toks, _RAW_LASER[kind], line_no))
            elif kind in _ROBOT_LASER:
                scans.append(_parse_robot(toks, _ROBOT_LASER[kind], line_no))
            elif kind == "PARAM" and len(toks) >= 3:
                params[toks[1]] = toks[2]
                unused[kind] += 1
            elif kind in _IGNORED_KINDS or (kind.isupper() and kind.replace("-", "").isalnum()):
                unused[kind] += 1  # another CARMEN message: not needed for laser SLAM
            else:
                raise _BadLineError(f"unknown message {kind[:40]!r}")
        except _BadLineError as exc:
            issues.append(LineIssue(line_no, line.rstrip("\n")[:_ISSUE_TEXT_CHARS], str(exc)))
    records = _carmen_records(
        scans, laser, max_range_m, params, odom_t, odom_pose, issues, unused, p
    )
    issues.sort(key=lambda i: i.line_no)
    return LaserLog(records, issues, p, "carmen", dict(unused))


def _carmen_records(
    scans: list[_Scan],
    laser: int,
    max_range_m: float | None,
    params: dict[str, str],
    odom_t: list[float],
    odom_pose: list[Pose2],
    issues: list[LineIssue],
    unused: Counter[str],
    path: Path,
) -> list[LaserRecord]:
    kinds = {s.kind for s in scans if s.laser == laser}
    chosen = next((k for k in ("robot", "old", "raw") if k in kinds), None)
    names = {"robot": "ROBOTLASER", "old": "FLASER/RLASER", "raw": "RAWLASER"}
    mine: list[_Scan] = []
    for s in scans:
        if s.laser == laser and s.kind == chosen:
            mine.append(s)
        else:
            unused[f"{names[s.kind]}{'' if s.kind == 'old' else s.laser}"] += 1
    if chosen == "old":
        if max_range_m is None:
            tops = [
                float(np.max(r)) for r in (s.ranges[np.isfinite(s.ranges)] for s in mine) if r.size
            ]
            max_range_m = max(tops) if tops else math.inf
        for s in mine:
            s.max_range = max_range_m
    if chosen != "raw" and odom_t:
        unused["ODOM"] += len(odom_t)  # the scans carry their own odometry pose
    if chosen == "raw":
        offset = _offset_params(params, laser)
        t_odo = np.asarray(odom_t, dtype=np.float64)
        order = np.argsort(t_odo, kind="stable")
        t_odo = t_odo[order]
        odo = np.asarray(odom_pose, dtype=np.float64).reshape(-1, 3)[order]
        t_scan = np.array([s.t_s for s in mine], dtype=np.float64)
        inside = (
            (t_scan >= t_odo[0]) & (t_scan <= t_odo[-1])
            if t_odo.size
            else np.zeros(t_scan.shape, bool)
        )
        poses = _interpolate_odometry(t_scan[inside], t_odo, odo) if t_odo.size else None
        kept: list[_Scan] = []
        k = 0
        for s, ok in zip(mine, inside.tolist(), strict=True):
            if not ok:
                issues.append(
                    LineIssue(s.line_no, "", f"no odometry around t={s.t_s:.6f} s: scan skipped")
                )
                continue
            assert poses is not None
            s.odom = (float(poses[k, 0]), float(poses[k, 1]), float(poses[k, 2]))
            s.offset = offset
            k += 1
            kept.append(s)
        mine = kept
    mine.sort(key=lambda s: s.t_s)
    out = []
    for s in mine:
        assert s.max_range is not None
        assert s.odom is not None
        assert s.offset is not None
        out.append(
            LaserRecord(
                t_s=s.t_s,
                ranges_m=_no_returns_to_nan(s.ranges, s.max_range),
                angle_min_rad=s.angle_min,
                angle_increment_rad=s.step,
                max_range_m=s.max_range,
                odom_pose=s.odom,
                laser_offset=s.offset,
            )
        )
    return out


# ---------------------------------------------------------------------------- dispatch


def _is_mcap(path: Path) -> bool:
    with path.open("rb") as f:
        return f.read(8) == b"\x89MCAP0\r\n"


def open_laser_log(path: str | Path, fmt: LogFormat = "auto") -> LaserLog:
    """Read a CARMEN or MCAP laser log; ``auto`` tells them apart by the MCAP magic bytes."""
    p = Path(path)
    if fmt not in ("auto", "carmen", "mcap"):
        raise ValueError(f"format must be auto, carmen or mcap, got {fmt!r}")
    if fmt == "mcap" or (fmt == "auto" and _is_mcap(p)):
        return read_mcap_laser(p)
    return read_carmen(p)


def read_mcap_laser(path: str | Path, *, sensor: str | None = None) -> LaserLog:
    """The laser scans of a cslam-hil daemon's MCAP log, with its estimate at each scan.

    Scans are the ``foxglove.LaserScan`` views on ``/laser/<sensor>`` (NaN ranges, ``null``
    in the JSON of older recordings, are no-returns); the pose is the daemon's
    ``/estimate`` ``pose_global`` interpolated at the scan's arrival time on the UTC scale
    (``time_utc_ns``), so the graph is seeded by what the boat itself estimated. The mount
    and the maximum range come from the configuration the daemon recorded in the ``cslam``
    metadata (``sensors.<sensor>.mount``, ``laser_features.max_range_m``); without it the
    mount is zero and the range unlimited. ``sensor`` picks one laser when the log has
    several (ValueError names them). Issues carry the message's index in the file (1-based)
    as their line number. A file cut short
    keeps every message before the cut.
    """
    import tomllib

    from cslam_hil.config import parse_config
    from cslam_hil.recording.estimate_record import estimate_document
    from cslam_hil.recording.reader import read_messages, read_metadata

    p = Path(path)
    messages, report = read_messages(p)
    issues: list[LineIssue] = []
    unused: Counter[str] = Counter()
    lasers = sorted({m.topic for m in messages if m.schema_name == "foxglove.LaserScan"})
    if sensor is not None:
        wanted = f"/laser/{sensor}"
        if wanted not in lasers:
            raise ValueError(f"{p}: no scans of laser {sensor!r} (laser topics: {lasers})")
    elif len(lasers) > 1:
        raise ValueError(f"{p}: several lasers ({', '.join(lasers)}): choose one with sensor=")
    elif lasers:
        wanted = lasers[0]
    else:
        wanted = ""
    name = wanted.rsplit("/", 1)[-1]

    offset: Pose2 = (0.0, 0.0, 0.0)
    max_range = math.inf
    config_text = read_metadata(p).get("cslam", {}).get("config")
    if config_text is not None:
        try:
            cfg = parse_config(tomllib.loads(config_text), source=f"{p} metadata")
        except (ValueError, tomllib.TOMLDecodeError) as exc:
            issues.append(LineIssue(0, "cslam metadata", f"configuration unreadable: {exc}"))
        else:
            max_range = float(cfg.laser_features.max_range_m)
            s = cfg.sensors.get(name)
            if s is not None:
                offset = (s.mount.x_m, s.mount.y_m, math.radians(s.mount.yaw_deg))

    est_t: list[int] = []
    est_pose: list[Pose2] = []
    scans: list[tuple[int, int, FloatArray, float, float]] = []  # index, t_ns, ranges, a0, da
    for index, m in enumerate(messages, start=1):
        try:
            if m.topic == "/estimate" and m.schema_name == "cslam.Estimate":
                doc = estimate_document(m.message_encoding, m.data)
                pose = doc["pose_global"]
                est_t.append(int(doc.get("time_utc_ns", m.log_time_ns)))
                est_pose.append(_pose([str(v) for v in pose[:3]], "pose_global"))
            elif m.topic == wanted:
                scans.append((index, m.log_time_ns, *_scan_view(m.decoded())))
            else:
                unused[m.topic] += 1
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            issues.append(LineIssue(index, m.topic, f"unreadable message: {exc}"))
    if report.error is not None:
        issues.append(
            LineIssue(
                len(messages) + 1,
                "",
                f"file ends early ({report.error}); the messages before are kept",
            )
        )

    order = np.argsort(np.asarray(est_t, dtype=np.int64), kind="stable")
    t_est = np.asarray(est_t, dtype=np.int64)[order]
    poses_est = np.asarray(est_pose, dtype=np.float64).reshape(-1, 3)[order]
    records: list[LaserRecord] = []
    for index, t_ns, ranges, a0, da in scans:
        if t_est.size == 0 or not (t_est[0] <= t_ns <= t_est[-1]):
            issues.append(LineIssue(index, wanted, f"no estimate around the scan at {t_ns} ns"))
            continue
        # Relative times keep the interpolation exact to the nanosecond in float64.
        q = _interpolate_odometry(
            np.array([float(t_ns - t_est[0])]), (t_est - t_est[0]).astype(np.float64), poses_est
        )[0]
        records.append(
            LaserRecord(
                t_s=t_ns * 1e-9,
                ranges_m=_no_returns_to_nan(ranges, max_range),
                angle_min_rad=a0,
                angle_increment_rad=da,
                max_range_m=max_range,
                odom_pose=(float(q[0]), float(q[1]), float(q[2])),
                laser_offset=offset,
            )
        )
    records.sort(key=lambda r: r.t_s)
    issues.sort(key=lambda i: i.line_no)
    return LaserLog(records, issues, p, "mcap", dict(unused))


def _scan_view(view: Any) -> tuple[FloatArray, float, float]:
    """A ``foxglove.LaserScan`` view as ``(ranges, start angle, step)``: the protobuf
    message (no-returns NaN), or the JSON document of older recordings (no-returns
    ``null``)."""
    if isinstance(view, dict):
        raw = view["ranges"]
        if not isinstance(raw, list):
            raise ValueError("ranges is not a list")
        ranges = np.array([np.nan if v is None else float(v) for v in raw], dtype=np.float64)
        start, end = float(view["start_angle"]), float(view["end_angle"])
    else:
        ranges = np.array(view.ranges, dtype=np.float64)
        start, end = float(view.start_angle), float(view.end_angle)
    if not (math.isfinite(start) and math.isfinite(end)):
        raise ValueError("start or end angle is not finite")
    n = ranges.shape[0]
    step = (end - start) / (n - 1) if n > 1 else 0.0
    return ranges, start, step
