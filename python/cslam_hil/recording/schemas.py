"""JSON schemas of what cslam-hil records, and builders of the matching JSON messages.

Foxglove schemas (``foxglove.*``, written from the field lists of the Foxglove message
reference, see docs/protocols.md, Foxglove views) are what a person opens in Foxglove: pose,
GPS fixes, laser scans, the map with covariance ellipses, transforms and log lines. The
``cslam.*`` schemas are ours: decoded messages, the full estimate, ticks and health (the raw
sensor bytes are binary, schemaless: recording/rawchunk.py). JSON rules: times are ``{sec, nsec}``,
bytes are base64 strings, enums integers.
"""

from __future__ import annotations

import base64
import math
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "SCHEMAS",
    "ellipse_points",
    "frame_transform",
    "location_fix",
    "log_message",
    "point_cloud",
    "pose_in_frame",
    "quaternion_z",
    "scene_update_features",
    "time_json",
]

JsonObject = dict[str, Any]

_TIME: JsonObject = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer"}},
}
_VECTOR3: JsonObject = {
    "type": "object",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
}
_QUATERNION: JsonObject = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")},
}
_POSE: JsonObject = {
    "type": "object",
    "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
}
_COLOR: JsonObject = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("r", "g", "b", "a")},
}


def _obj(title: str, properties: JsonObject) -> JsonObject:
    return {"title": title, "type": "object", "properties": properties}


SCHEMAS: dict[str, JsonObject] = {
    "foxglove.PoseInFrame": _obj(
        "foxglove.PoseInFrame",
        {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    ),
    "foxglove.FrameTransform": _obj(
        "foxglove.FrameTransform",
        {
            "timestamp": _TIME,
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": _VECTOR3,
            "rotation": _QUATERNION,
        },
    ),
    "foxglove.LocationFix": _obj(
        "foxglove.LocationFix",
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "latitude": {"type": "number"},
            "longitude": {"type": "number"},
            "altitude": {"type": "number"},
            "position_covariance": {
                "type": "array",
                "items": {"type": "number"},
                "minItems": 9,
                "maxItems": 9,
            },
            "position_covariance_type": {"type": "integer", "enum": [0, 1, 2, 3]},
        },
    ),
    "foxglove.LaserScan": _obj(
        "foxglove.LaserScan",
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": _POSE,
            "start_angle": {"type": "number"},
            "end_angle": {"type": "number"},
            "ranges": {"type": "array", "items": {"type": ["number", "null"]}},
            "intensities": {"type": "array", "items": {"type": "number"}},
        },
    ),
    "foxglove.PointCloud": _obj(
        "foxglove.PointCloud",
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": _POSE,
            "point_stride": {"type": "integer", "minimum": 0},
            "fields": {
                "type": "array",
                "items": _obj(
                    "foxglove.PackedElementField",
                    {
                        "name": {"type": "string"},
                        "offset": {"type": "integer", "minimum": 0},
                        "type": {"type": "integer"},
                    },
                ),
            },
            "data": {"type": "string", "contentEncoding": "base64"},
        },
    ),
    "foxglove.SceneUpdate": _obj(
        "foxglove.SceneUpdate",
        {
            "deletions": {
                "type": "array",
                "items": _obj(
                    "foxglove.SceneEntityDeletion",
                    {
                        "timestamp": _TIME,
                        "type": {"type": "integer", "enum": [0, 1]},
                        "id": {"type": "string"},
                    },
                ),
            },
            "entities": {
                "type": "array",
                "items": _obj(
                    "foxglove.SceneEntity",
                    {
                        "timestamp": _TIME,
                        "frame_id": {"type": "string"},
                        "id": {"type": "string"},
                        "lifetime": _TIME,
                        "frame_locked": {"type": "boolean"},
                        "metadata": {"type": "array"},
                        "arrows": {"type": "array"},
                        "cubes": {"type": "array"},
                        "spheres": {
                            "type": "array",
                            "items": _obj(
                                "foxglove.SpherePrimitive",
                                {"pose": _POSE, "size": _VECTOR3, "color": _COLOR},
                            ),
                        },
                        "cylinders": {"type": "array"},
                        "lines": {
                            "type": "array",
                            "items": _obj(
                                "foxglove.LinePrimitive",
                                {
                                    "type": {"type": "integer", "enum": [0, 1, 2]},
                                    "pose": _POSE,
                                    "thickness": {"type": "number"},
                                    "scale_invariant": {"type": "boolean"},
                                    "points": {"type": "array", "items": _VECTOR3},
                                    "color": _COLOR,
                                    "colors": {"type": "array", "items": _COLOR},
                                    "indices": {"type": "array", "items": {"type": "integer"}},
                                },
                            ),
                        },
                        "triangles": {"type": "array"},
                        "texts": {"type": "array"},
                        "models": {"type": "array"},
                    },
                ),
            },
        },
    ),
    "foxglove.Log": _obj(
        "foxglove.Log",
        {
            "timestamp": _TIME,
            "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    ),
    "cslam.Tick": _obj(
        "cslam.Tick",
        {"host_mono_ns": {"type": "integer"}, "host_utc_ns": {"type": "integer"}},
    ),
    "cslam.Estimate": _obj(
        "cslam.Estimate",
        {
            "time_ns": {"type": "integer"},
            "time_utc_ns": {"type": "integer"},
            "submap": {"type": "integer"},
            "pose_local": {"type": "array", "items": {"type": "number"}},
            "pose_global": {"type": "array", "items": {"type": "number"}},
            "covariance_pose": {"type": "array", "items": {"type": "number"}},
            "num_features": {"type": "integer"},
            "degraded": {"type": "boolean"},
        },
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


def time_json(ns: int) -> JsonObject:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def quaternion_z(yaw_rad: float) -> JsonObject:
    """Rotation about +z (ENU yaw) as a quaternion."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * yaw_rad), "w": math.cos(0.5 * yaw_rad)}


def _pose_json(x: float, y: float, yaw: float) -> JsonObject:
    return {"position": {"x": x, "y": y, "z": 0.0}, "orientation": quaternion_z(yaw)}


def pose_in_frame(time_ns: int, frame_id: str, x: float, y: float, yaw: float) -> JsonObject:
    return {"timestamp": time_json(time_ns), "frame_id": frame_id, "pose": _pose_json(x, y, yaw)}


_FLOAT32 = 7  # foxglove.NumericType


def point_cloud(time_ns: int, frame_id: str, xyzi: npt.ArrayLike) -> JsonObject:
    """``foxglove.PointCloud`` of points ``(N, 4)`` rows x, y, z, intensity (float32,
    little-endian, 16 bytes a point), in ``frame_id`` at its origin."""
    a = np.ascontiguousarray(xyzi, dtype="<f4").reshape(-1, 4)
    return {
        "timestamp": time_json(time_ns),
        "frame_id": frame_id,
        "pose": _pose_json(0.0, 0.0, 0.0),
        "point_stride": 16,
        "fields": [
            {"name": name, "offset": 4 * k, "type": _FLOAT32}
            for k, name in enumerate(("x", "y", "z", "intensity"))
        ],
        "data": base64.b64encode(a.tobytes()).decode("ascii"),
    }


def frame_transform(
    time_ns: int, parent: str, child: str, x: float, y: float, yaw: float
) -> JsonObject:
    return {
        "timestamp": time_json(time_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": x, "y": y, "z": 0.0},
        "rotation": quaternion_z(yaw),
    }


def location_fix(
    time_ns: int,
    frame_id: str,
    lat_deg: float,
    lon_deg: float,
    alt_m: float | None,
    std_east_m: float | None,
    std_north_m: float | None,
    std_up_m: float | None,
) -> JsonObject:
    known = std_east_m is not None and std_north_m is not None
    e = std_east_m if std_east_m is not None else 0.0
    n = std_north_m if std_north_m is not None else 0.0
    u = std_up_m if std_up_m is not None else 0.0
    return {
        "timestamp": time_json(time_ns),
        "frame_id": frame_id,
        "latitude": lat_deg,
        "longitude": lon_deg,
        "altitude": alt_m if alt_m is not None else 0.0,
        "position_covariance": [e * e, 0.0, 0.0, 0.0, n * n, 0.0, 0.0, 0.0, u * u],
        "position_covariance_type": 2 if known else 0,
    }


def log_message(time_ns: int, level: int, message: str, name: str) -> JsonObject:
    return {
        "timestamp": time_json(time_ns),
        "level": level,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }


def ellipse_points(
    x: float, y: float, cov: list[list[float]], n_sigma: float = 2.0, n: int = 24
) -> list[JsonObject]:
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
        pts.append({"x": x + ct * u - st * v, "y": y + st * u + ct * v, "z": 0.0})
    return pts


def scene_update_features(
    time_ns: int,
    frame_id: str,
    entity_id: str,
    features: list[tuple[float, float, list[list[float]]]],
    rgba: tuple[float, float, float, float] = (1.0, 0.6, 0.0, 1.0),
) -> JsonObject:
    """One entity holding every feature as a sphere plus its 2-sigma covariance ellipse."""
    color = {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]}
    identity = _pose_json(0.0, 0.0, 0.0)
    return {
        "deletions": [],
        "entities": [
            {
                "timestamp": time_json(time_ns),
                "frame_id": frame_id,
                "id": entity_id,
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False,
                "metadata": [],
                "arrows": [],
                "cubes": [],
                "spheres": [
                    {
                        "pose": _pose_json(fx, fy, 0.0),
                        "size": {"x": 0.3, "y": 0.3, "z": 0.3},
                        "color": color,
                    }
                    for fx, fy, _ in features
                ],
                "cylinders": [],
                "lines": [
                    {
                        "type": 1,
                        "pose": identity,
                        "thickness": 0.05,
                        "scale_invariant": False,
                        "points": ellipse_points(fx, fy, cov),
                        "color": color,
                        "colors": [],
                        "indices": [],
                    }
                    for fx, fy, cov in features
                ],
                "triangles": [],
                "texts": [],
                "models": [],
            }
        ],
    }
