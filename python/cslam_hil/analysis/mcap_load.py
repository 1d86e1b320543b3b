"""Read cslam-hil MCAP logs into :class:`~cslam_hil.analysis.tracks.LogData`, salvaging
truncated files.

The reader walks records sequentially (:mod:`cslam_hil.recording.salvage`) instead of
seeking to the summary, so a log cut short by a crash or SIGKILL still yields every complete
message before the cut, and a damaged chunk costs that chunk only: the missing footer, the
torn last record and the skipped stretches are reported as truncation, not as an error. A
progress callback gets (bytes read, file size).

Recognized content (schema name, else topic suffix), JSON-encoded but for the Foxglove views:

- ``cslam.VehicleEstimate`` (topics ``/<vehicle>/estimate``, ``/<vehicle>/estimate/<label>``):
  ``vehicle``, ``label`` ("clsf", "single", ...), ``x_m``, ``y_m``, ``yaw_rad``,
  ``P_xy_m2`` (2x2) or ``covariance`` (3x3 row-major over x, y, yaw).
- ``cslam.Estimate`` (a boat daemon's ``/estimate``; protobuf, or the JSON of older
  recordings: recording/estimate_record.py): ``pose_global`` and ``covariance_pose``.
- ``foxglove.PoseInFrame`` with a sibling covariance is not enough for the figures; poses
  without covariance are read with zero covariance.
- ``foxglove.LocationFix`` (GNSS fixes; protobuf, decoded against the file's schema, or
  the JSON of older recordings): converted to ENU with the log's origin (metadata ``cslam``
  ``origin_lat_deg``/``origin_lon_deg``, else the first fix).
- ``cslam.GlobalMap``: ``features`` [{``x_m``, ``y_m``, ``P_xy_m2``}].
- ``cslam.FusionSummary``: one per fusion (its log time is the fusion time).
- ``cslam.Health`` (``/health``): whether the boat judged its estimate inconsistent (NIS
  persistently above its bound) at each snapshot.
- metadata ``cslam``: vehicle, origin, ``gps_withheld_after_ns``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Schema

from cslam_hil.analysis.tracks import FeatureMap, FixSeries, LogData, Track
from cslam_hil.recording.estimate_record import estimate_document
from cslam_hil.recording.view_decoder import decode_record

__all__ = ["ProgressFn", "load_logs"]

ProgressFn = Callable[[int, int], None]


class _TrackBuilder:
    def __init__(self, vehicle: str, label: str) -> None:
        self.vehicle, self.label = vehicle, label
        self.t: list[int] = []
        self.xy: list[tuple[float, float]] = []
        self.yaw: list[float] = []
        self.P: list[list[list[float]]] = []
        self.Pyaw: list[float] = []

    def build(self) -> Track:
        return Track(
            self.vehicle,
            self.label,
            np.asarray(self.t, dtype=np.int64),
            np.asarray(self.xy, dtype=np.float64).reshape(-1, 2),
            np.asarray(self.yaw, dtype=np.float64),
            np.asarray(self.P, dtype=np.float64).reshape(-1, 2, 2),
            np.asarray(self.Pyaw, dtype=np.float64) if self.Pyaw else None,
        )


def _vehicle_from_topic(topic: str) -> str:
    parts = [p for p in topic.split("/") if p]
    return parts[0] if parts else ""


class _Collector:
    def __init__(self) -> None:
        self.data = LogData()
        self.tracks: dict[tuple[str, str], _TrackBuilder] = {}
        self.fixes: dict[str, list[tuple[int, float, float, float]]] = {}

    def estimate(self, topic: str, log_time: int, doc: dict[str, Any]) -> None:
        vehicle = str(doc.get("vehicle") or _vehicle_from_topic(topic))
        label = str(doc.get("label") or "estimate")
        b = self.tracks.setdefault((vehicle, label), _TrackBuilder(vehicle, label))
        t = int(doc.get("t_ns", log_time))
        if "P_xy_m2" in doc:
            P = [[float(v) for v in row] for row in doc["P_xy_m2"]]
            pyaw = doc.get("P_yaw_rad2")
        elif "covariance" in doc:
            c = [float(v) for v in doc["covariance"]]
            P = [[c[0], c[1]], [c[3], c[4]]]
            pyaw = c[8]
        else:
            P = [[0.0, 0.0], [0.0, 0.0]]
            pyaw = None
        b.t.append(t)
        b.xy.append((float(doc["x_m"]), float(doc["y_m"])))
        b.yaw.append(float(doc.get("yaw_rad", 0.0)))
        b.P.append(P)
        if pyaw is not None:
            b.Pyaw.append(float(pyaw))

    def location_fix(
        self, topic: str, log_time: int, doc: dict[str, Any], vehicle: str | None = None
    ) -> None:
        lat, lon = doc.get("latitude"), doc.get("longitude")
        if lat is None or lon is None or not np.isfinite(lat) or not np.isfinite(lon):
            return
        cov = doc.get("position_covariance") or [0.0] * 9
        sigma = float(np.sqrt(max(0.0, 0.5 * (float(cov[0]) + float(cov[4])))))
        vehicle = vehicle or _vehicle_from_topic(topic)
        # The fix's own epoch when recorded (LocationFix.timestamp): NMEA arrives tens of
        # milliseconds after the epoch it describes, 5-10 cm at a boat's speed.
        ts = doc.get("timestamp")
        t = log_time
        if isinstance(ts, dict) and "sec" in ts:
            t = int(ts["sec"]) * 1_000_000_000 + int(ts.get("nsec", 0))
        self.fixes.setdefault(vehicle, []).append((t, float(lat), float(lon), sigma))

    def global_map(self, log_time: int, doc: dict[str, Any]) -> None:
        feats = doc.get("features", [])
        xy = np.asarray([(float(f["x_m"]), float(f["y_m"])) for f in feats], dtype=float)
        P = np.asarray([f.get("P_xy_m2", [[0.0, 0.0], [0.0, 0.0]]) for f in feats], dtype=float)
        self.data.feature_maps.append(
            FeatureMap(
                int(doc.get("t_ns", log_time)),
                xy.reshape(-1, 2),
                P.reshape(-1, 2, 2),
                str(doc.get("label", "global")),
            )
        )

    def finish(self) -> LogData:
        from cslam_hil.runtime.geodesy import LocalTangentPlane

        d = self.data
        for key, b in self.tracks.items():
            d.tracks[key] = b.build()
        if self.fixes:
            if d.origin_lat_lon_deg is None:
                first = min((f for fs in self.fixes.values() for f in fs), key=lambda f: f[0])
                d.origin_lat_lon_deg = (first[1], first[2])
            ltp = LocalTangentPlane(*d.origin_lat_lon_deg)
            for vehicle, fs in self.fixes.items():
                # Sorted, one per epoch: a boat's log and its replay both hold its fixes.
                fs = sorted({f[0]: f for f in fs}.values())
                enu = np.asarray([ltp.to_enu(lat, lon)[:2] for _, lat, lon, _ in fs])
                d.gps[vehicle] = FixSeries(
                    vehicle,
                    np.asarray([f[0] for f in fs], dtype=np.int64),
                    enu.reshape(-1, 2),
                    np.asarray([f[3] for f in fs]),
                )
        d.fusion_times_ns = sorted(set(d.fusion_times_ns))
        return d


def _records(path: Path, progress: ProgressFn | None, errors: list[str]) -> Iterable[Any]:
    """The readable records of ``path``; what was skipped (a torn end, a damaged chunk)
    goes to ``errors``, one line per file."""
    from cslam_hil.recording.salvage import SalvageReport, salvage_records

    report = SalvageReport()
    yield from salvage_records(path, report, progress)
    if report.skipped:
        parts = [str(s) for s in report.skipped]
        more = f"; and {len(parts) - 3} more" if len(parts) > 3 else ""
        errors.append(f"{path}: skipped " + "; ".join(parts[:3]) + more)


def load_logs(paths: list[Path], progress: ProgressFn | None = None) -> LogData:
    """Read every log in ``paths`` into one :class:`LogData`."""
    from mcap.records import Channel, Message, Metadata

    col = _Collector()
    for path in paths:
        schemas: dict[int, Schema] = {}
        channels: dict[int, tuple[str, Schema | None, str]] = {}  # id -> topic, schema, encoding
        file_meta: dict[str, str] = {}  # this file's: vehicle and label of a daemon's log
        for rec in _records(path, progress, col.data.truncated_files):
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id), rec.message_encoding)
            elif isinstance(rec, Metadata) and rec.name == "cslam":
                file_meta.update(rec.metadata)
                col.data.metadata.update(
                    {k: v for k, v in rec.metadata.items() if k not in ("vehicle", "label")}
                )
                lat = rec.metadata.get("origin_lat_deg")
                lon = rec.metadata.get("origin_lon_deg")
                if lat and lon and col.data.origin_lat_lon_deg is None:
                    col.data.origin_lat_lon_deg = (float(lat), float(lon))
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    continue
                _dispatch(col, ch[0], ch[1], ch[2], rec.log_time, rec.data, file_meta)
    return col.finish()


def _label_from_topic(topic: str) -> str:
    parts = [p for p in topic.split("/") if p]
    if len(parts) >= 3 and parts[-2] == "estimate":
        return parts[-1]
    return "estimate"


def _is_document(doc: object) -> bool:
    return isinstance(doc, dict)


def _fix_document(fix: Any) -> dict[str, Any]:
    """A protobuf ``foxglove.LocationFix`` as the fields of its JSON form that are read."""
    return {
        "latitude": fix.latitude,
        "longitude": fix.longitude,
        "position_covariance": list(fix.position_covariance),
        "timestamp": {"sec": fix.timestamp.seconds, "nsec": fix.timestamp.nanos},
    }


def _dispatch(
    col: _Collector,
    topic: str,
    schema_record: Schema | None,
    message_encoding: str,
    log_time: int,
    data: bytes,
    file_meta: dict[str, str] | None = None,
) -> None:
    meta = file_meta or {}
    schema = schema_record.name if schema_record is not None else ""
    kind: str | None = {
        "cslam.VehicleEstimate": "estimate",
        "cslam.Estimate": "core_estimate",
        "foxglove.LocationFix": "fix",
        "cslam.GlobalMap": "map",
        "cslam.FusionSummary": "fusion",
        "cslam.Health": "health",
    }.get(schema)
    if schema == "cslam.Message":  # generic JSON documents: told apart by topic
        kind = {"/fusion/map": "map", "/fusion/summary": "fusion"}.get(topic)
    if kind is None:
        return
    doc: Any
    try:
        if kind == "core_estimate":  # protobuf, or JSON in recordings made before
            doc = estimate_document(message_encoding, data)
        else:
            doc = decode_record(schema_record, message_encoding, data)
    except (UnicodeDecodeError, ValueError):  # JSONDecodeError is a ValueError
        return
    if message_encoding == "protobuf" and kind != "core_estimate":
        # The views since they are Foxglove's own messages.
        doc = _fix_document(doc) if kind == "fix" else None
    if not _is_document(doc):
        return
    col.data.messages_read += 1
    if kind == "estimate":
        col.estimate(topic, log_time, doc)
    elif kind == "core_estimate":
        # The daemon's estimate: pose_global (x, y, yaw) and its 3x3 covariance, row-major.
        pose = doc.get("pose_global")
        if not pose or len(pose) < 3:
            return
        col.estimate(
            topic,
            log_time,
            {
                "vehicle": doc.get("vehicle") or meta.get("vehicle") or _vehicle_from_topic(topic),
                "label": doc.get("label") or meta.get("label") or _label_from_topic(topic),
                # A daemon's time_ns is its monotonic clock; time_utc_ns the same instant in UTC.
                "t_ns": int(doc.get("time_utc_ns", doc.get("time_ns", log_time))),
                "x_m": pose[0],
                "y_m": pose[1],
                "yaw_rad": pose[2],
                **(
                    {"covariance": doc["covariance_pose"]}
                    if len(doc.get("covariance_pose") or []) == 9
                    else {}
                ),
            },
        )
    elif kind == "fix":
        # A daemon records its receivers' fixes on /gps/<sensor>: the vehicle is the file's.
        vehicle = meta.get("vehicle") if topic.startswith("/gps/") else None
        col.location_fix(topic, log_time, doc, vehicle)
    elif kind == "map":
        col.global_map(log_time, doc)
    elif kind == "health":
        # The boat's NIS judgement (runtime/consistency.py); older logs have none.
        c = doc.get("consistency")
        if isinstance(c, dict):
            vehicle = str(meta.get("vehicle") or _vehicle_from_topic(topic))
            bad = bool(c.get("inconsistent"))
            col.data.consistency.append((log_time, vehicle, bad, str(doc.get("reason", ""))))
    else:
        col.data.fusion_times_ns.append(int(doc.get("t_ns", log_time)))
