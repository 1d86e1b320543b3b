"""The schemas of what cslam-hil records, and the builders of the Foxglove views.

The views a person opens in Foxglove (``foxglove.*``: pose, transforms, GNSS fixes, laser
scans, point clouds, the map with covariance ellipses, log lines) are the official Foxglove
messages as foxglove-sdk carries them: protobuf, encoded by the SDK's own classes
(``foxglove.messages``), with the SDK's descriptor as the MCAP schema. Nothing of those
schemas is written here, so the recording and the live view cannot drift from what Foxglove
expects. The ``cslam.*`` schemas are ours, JSON with JSON schemas: decoded messages, ticks
and health; the full estimate and a high-rate IMU's frames are protobuf (``cslam.Estimate``,
recording/estimate_record.py; ``cslam.ImuBatch``, recording/imu_record.py); the raw sensor
bytes are binary, schemaless (recording/rawchunk.py).

One record, one encoding: the recorder writes these bytes to the MCAP file and hands the
same bytes to the live view (recording/live.py).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import foxglove.messages as fm
import numpy as np
import numpy.typing as npt

from cslam_hil.recording.estimate_record import ESTIMATE_SCHEMA
from cslam_hil.recording.estimate_record import SCHEMA_NAME as ESTIMATE_SCHEMA_NAME
from cslam_hil.recording.imu_record import IMU_BATCH_SCHEMA
from cslam_hil.recording.imu_record import SCHEMA_NAME as IMU_SCHEMA_NAME

__all__ = [
    "SCHEMAS",
    "channel_schema",
    "ellipse_points",
    "frame_transform",
    "laser_scan",
    "location_fix",
    "log_level",
    "log_message",
    "point_cloud",
    "pose_in_frame",
    "quaternion_z",
    "scene_update_features",
    "schema_record",
]

JsonObject = dict[str, Any]
FOXGLOVE_PREFIX = "foxglove."
_SCHEMA_RECORDS: dict[str, tuple[str, bytes]] = {}


def _obj(title: str, properties: JsonObject) -> JsonObject:
    return {"title": title, "type": "object", "properties": properties}


SCHEMAS: dict[str, JsonObject] = {
    "cslam.Tick": _obj(
        "cslam.Tick",
        {"host_mono_ns": {"type": "integer"}, "host_utc_ns": {"type": "integer"}},
    ),
    "cslam.Health": _obj("cslam.Health", {"degraded": {"type": "boolean"}}),
    "cslam.LinkEvent": _obj(
        "cslam.LinkEvent",
        {
            "kind": {"type": "string", "enum": ["close_submap", "origin"]},
            "submap": {"type": "integer"},
            "origin": {"type": "array", "items": {"type": "number"}},
            "covariance": {"type": "array", "items": {"type": "number"}},
            "host_mono_ns": {"type": "integer"},
            "host_utc_ns": {"type": "integer"},
        },
    ),
    "cslam.Message": {"title": "cslam.Message", "type": "object"},
    "cslam.MessageBatch": _obj(
        "cslam.MessageBatch",
        {
            "type": {"type": "string"},
            "sensor": {"type": "string"},
            "count": {"type": "integer"},
            "fields": {"type": "object", "additionalProperties": {"type": "array"}},
        },
    ),
}


def schema_record(name: str) -> tuple[str, bytes]:
    """``(schema encoding, schema data)`` of a schema name for an MCAP Schema record or a
    live channel: the SDK's protobuf descriptor for ``foxglove.*``, ours for ``cslam.*``
    (JSON schemas, and the protobuf descriptors of ``cslam.Estimate`` and ``cslam.ImuBatch``,
    recording/estimate_record.py and imu_record.py). ValueError for a name neither knows."""
    record = _SCHEMA_RECORDS.get(name)
    if record is not None:
        return record
    if name == IMU_SCHEMA_NAME:
        record = ("protobuf", IMU_BATCH_SCHEMA)
    elif name == ESTIMATE_SCHEMA_NAME:
        record = ("protobuf", ESTIMATE_SCHEMA)
    elif name.startswith(FOXGLOVE_PREFIX):
        cls = getattr(fm, name[len(FOXGLOVE_PREFIX) :], None)
        if cls is None or not hasattr(cls, "get_schema"):
            raise ValueError(f"unknown schema {name!r}")
        schema = cls.get_schema()
        record = (str(schema.encoding), bytes(schema.data))
    else:
        doc = SCHEMAS.get(name)
        if doc is None:
            raise ValueError(f"unknown schema {name!r}")
        record = ("jsonschema", json.dumps(doc, separators=(",", ":")).encode())
    _SCHEMA_RECORDS[name] = record
    return record


def channel_schema(name: str, message_encoding: str) -> tuple[str, bytes]:
    """:func:`schema_record` for a channel of ``message_encoding``; ValueError when the
    two do not go together (JSON records under a protobuf schema, or the reverse)."""
    encoding, data = schema_record(name)
    if (encoding == "protobuf") != (message_encoding == "protobuf"):
        raise ValueError(f"{name!r} records are {encoding}, not {message_encoding}")
    return encoding, data


def _time(ns: int) -> fm.Timestamp:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return fm.Timestamp(sec, nsec)


def quaternion_z(yaw_rad: float) -> fm.Quaternion:
    """Rotation about +z (ENU yaw) as a quaternion."""
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw_rad), w=math.cos(0.5 * yaw_rad))


def _pose(x: float, y: float, yaw: float) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=0.0), orientation=quaternion_z(yaw))


_IDENTITY = _pose(0.0, 0.0, 0.0)


def pose_in_frame(time_ns: int, frame_id: str, x: float, y: float, yaw: float) -> bytes:
    return fm.PoseInFrame(
        timestamp=_time(time_ns), frame_id=frame_id, pose=_pose(x, y, yaw)
    ).encode()


def frame_transform(time_ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> bytes:
    return fm.FrameTransform(
        timestamp=_time(time_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=fm.Vector3(x=x, y=y, z=0.0),
        rotation=quaternion_z(yaw),
    ).encode()


def laser_scan(
    time_ns: int,
    frame_id: str,
    start_angle_rad: float,
    increment_rad: float,
    ranges_m: npt.ArrayLike,
) -> bytes:
    """A scan in the scanner's frame; no-returns stay NaN (Foxglove draws no point)."""
    r = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
    n = r.shape[0]
    return fm.LaserScan(
        timestamp=_time(time_ns),
        frame_id=frame_id,
        pose=_IDENTITY,
        start_angle=start_angle_rad,
        end_angle=start_angle_rad + increment_rad * max(n - 1, 0),
        ranges=r.tolist(),
        intensities=[],
    ).encode()


_XYZI_FIELDS = [
    fm.PackedElementField(name=name, offset=4 * k, type=fm.PackedElementFieldNumericType.Float32)
    for k, name in enumerate(("x", "y", "z", "intensity"))
]


def point_cloud(time_ns: int, frame_id: str, xyzi: npt.ArrayLike) -> bytes:
    """``foxglove.PointCloud`` of points ``(N, 4)`` rows x, y, z, intensity (float32,
    little-endian, 16 bytes a point), in ``frame_id`` at its origin."""
    a = np.ascontiguousarray(xyzi, dtype="<f4").reshape(-1, 4)
    return fm.PointCloud(
        timestamp=_time(time_ns),
        frame_id=frame_id,
        pose=_IDENTITY,
        point_stride=16,
        fields=_XYZI_FIELDS,
        data=a.tobytes(),
    ).encode()


_COVARIANCE_TYPE = fm.LocationFixPositionCovarianceType


def location_fix(
    time_ns: int,
    frame_id: str,
    lat_deg: float,
    lon_deg: float,
    alt_m: float | None,
    std_east_m: float | None,
    std_north_m: float | None,
    std_up_m: float | None,
) -> bytes:
    """A fix with its ENU covariance: east, north, up variances on the diagonal, "diagonal
    known" when the receiver gave its standard deviations, else "unknown"."""
    known = std_east_m is not None and std_north_m is not None
    e = std_east_m if std_east_m is not None else 0.0
    n = std_north_m if std_north_m is not None else 0.0
    u = std_up_m if std_up_m is not None else 0.0
    return fm.LocationFix(
        timestamp=_time(time_ns),
        frame_id=frame_id,
        latitude=lat_deg,
        longitude=lon_deg,
        altitude=alt_m if alt_m is not None else 0.0,
        position_covariance=[e * e, 0.0, 0.0, 0.0, n * n, 0.0, 0.0, 0.0, u * u],
        position_covariance_type=(
            _COVARIANCE_TYPE.DiagonalKnown if known else _COVARIANCE_TYPE.Unknown
        ),
    ).encode()


_LEVELS = (
    fm.LogLevel.Unknown,
    fm.LogLevel.Debug,
    fm.LogLevel.Info,
    fm.LogLevel.Warning,
    fm.LogLevel.Error,
    fm.LogLevel.Fatal,
)


# MAVLink severity (STATUSTEXT) -> foxglove.Log level; anything else is INFO.
_LOG_LEVEL_OF_SEVERITY = {2: 4, 3: 4, 4: 3, 6: 2}


def log_level(mav_severity: int) -> int:
    """The foxglove.Log level of a MAVLink severity (critical and error: ERROR, warning:
    WARNING, the rest: INFO)."""
    return _LOG_LEVEL_OF_SEVERITY.get(mav_severity, 2)


def log_message(time_ns: int, level: int, message: str, name: str) -> bytes:
    """A log line, ``level`` as Foxglove numbers them (1 debug .. 5 fatal)."""
    if not 0 <= level < len(_LEVELS):
        raise ValueError(f"log level must be 0 to 5, got {level}")
    return fm.Log(
        timestamp=_time(time_ns), level=_LEVELS[level], message=message, name=name
    ).encode()


def ellipse_points(
    x: float, y: float, cov: Sequence[Sequence[float]], n_sigma: float = 2.0, n: int = 24
) -> list[tuple[float, float]]:
    """Points of the n-sigma ellipse of a 2x2 covariance around (x, y)."""
    a, b, c = cov[0][0], cov[0][1], cov[1][1]
    # Eigen-decomposition of the symmetric 2x2 matrix in closed form.
    mean = 0.5 * (a + c)
    diff = math.hypot(0.5 * (a - c), b)
    l1, l2 = max(mean + diff, 0.0), max(mean - diff, 0.0)
    theta = 0.5 * math.atan2(2.0 * b, a - c)
    s1, s2 = n_sigma * math.sqrt(l1), n_sigma * math.sqrt(l2)
    ct, st = math.cos(theta), math.sin(theta)
    pts = []
    for k in range(n):
        t = 2.0 * math.pi * k / n
        u, v = s1 * math.cos(t), s2 * math.sin(t)
        pts.append((x + ct * u - st * v, y + st * u + ct * v))
    return pts


def scene_update_features(
    time_ns: int,
    frame_id: str,
    entity_id: str,
    features: Sequence[tuple[float, float, Sequence[Sequence[float]]]],
    rgba: tuple[float, float, float, float] = (1.0, 0.6, 0.0, 1.0),
    metadata: dict[str, str] | None = None,
) -> bytes:
    """One entity holding every feature as a sphere plus its 2-sigma covariance ellipse
    (a closed line loop); ``metadata`` as the entity's key-value pairs."""
    color = fm.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    size = fm.Vector3(x=0.3, y=0.3, z=0.3)
    entity = fm.SceneEntity(
        timestamp=_time(time_ns),
        frame_id=frame_id,
        id=entity_id,
        lifetime=fm.Duration(0, 0),
        frame_locked=False,
        metadata=[fm.KeyValuePair(key=k, value=v) for k, v in (metadata or {}).items()],
        spheres=[
            fm.SpherePrimitive(pose=_pose(fx, fy, 0.0), size=size, color=color)
            for fx, fy, _ in features
        ],
        lines=[
            fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineLoop,
                pose=_IDENTITY,
                thickness=0.05,
                scale_invariant=False,
                points=[fm.Point3(x=px, y=py, z=0.0) for px, py in ellipse_points(fx, fy, cov)],
                color=color,
            )
            for fx, fy, cov in features
        ],
    )
    return fm.SceneUpdate(deletions=[], entities=[entity]).encode()
