"""The boat's recording: what its core did, as MCAP records (an observer of the core).

The core (``runtime/boat_core.py``) calls one method per thing it did; this module decides
how each becomes records, and nothing here feeds back into the core:

- the replayable events: every read's bytes and every connection change on
  ``/raw/<sensor>`` (binary, see rawchunk.py), the ticks that changed anything on
  ``/cslam/tick`` and the fleet link's events on ``/link/in``, each with the core's event
  sequence number, so ``cslam-hil replay`` can feed them back in order;
- the decoded messages, batched per sensor column-wise on ``/sensors/<sensor>``
  (``cslam.MessageBatch``, JSON; a high-rate IMU's frames ``cslam.ImuBatch``, protobuf
  columns, imu_record.py): a 1 kHz FOG costs one record per 100 ms, not a thousand a
  second;
- the estimates (``/estimate``, every publication, ``cslam.Estimate`` in protobuf:
  estimate_record.py) and the Foxglove views a person looks at (the official Foxglove
  messages, protobuf: schemas.py): ``/pose`` and ``/tf`` at the pose rate,
  ``/gps/<sensor>`` fixes, ``/laser/<sensor>`` scans, a lidar turn now and then on
  ``/cloud/<sensor>``, the sub-map's features on ``/map``, ``/log`` lines and ``/health``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cslam_hil.messages import (
    ClosedSubmap,
    EstimateOut,
    GpsFix,
    ImuBatch,
    LaserScan,
    Message,
    PointCloud,
    Stamp,
)
from cslam_hil.recording import schemas as fx
from cslam_hil.recording.estimate_record import SCHEMA_NAME as ESTIMATE_SCHEMA_NAME
from cslam_hil.recording.estimate_record import encode_estimate
from cslam_hil.recording.imu_record import SCHEMA_NAME as IMU_SCHEMA_NAME
from cslam_hil.recording.imu_record import encode_imu_batches
from cslam_hil.recording.json_text import batch_json, field_names, jsonable
from cslam_hil.recording.rawchunk import RAW_ENCODING, encode_raw
from cslam_hil.recording.writer import McapRecorder

__all__ = ["LINK_TOPIC", "RAW_PREFIX", "TICK_TOPIC", "BoatRecorder"]

TICK_TOPIC = "/cslam/tick"
LINK_TOPIC = "/link/in"
RAW_PREFIX = "/raw/"
_BATCH_NS = 100_000_000
_BATCH_MAX = 200
_FRAME = "enu"


class BoatRecorder:
    """Writes a boat core's records to ``mcap``; see the module docstring.

    ``name``: the boat's name on its log lines. ``record_decoded``: record decoded sensor
    messages besides the raw bytes. ``point_cloud_hz``: rate of the lidar cloud view (0:
    none).
    """

    def __init__(
        self, mcap: McapRecorder, *, name: str, record_decoded: bool, point_cloud_hz: float
    ) -> None:
        self.mcap = mcap
        self.name = name
        self.record_decoded = record_decoded
        self.point_cloud_hz = point_cloud_hz
        self._batches: dict[str, list[Message]] = {}
        # High-rate IMU reads batched as they came (see imu_batch): the first read's
        # stamps, the reads, the frame count.
        self._imu_batches: dict[str, tuple[int, int, list[ImuBatch], int]] = {}
        self._next_cloud_ns: dict[str, int] = {}  # per lidar: earliest next cloud view

    # --- the replayable events ---------------------------------------------------------

    def raw(self, sensor: str, kind: str, stamp: Stamp, sequence: int, data: bytes = b"") -> None:
        """A read's bytes (``kind`` "data") or a connection change ("open", "close")."""
        self.mcap.write(
            RAW_PREFIX + sensor,
            "",
            encode_raw(kind, stamp.host_mono_ns, stamp.host_utc_ns, data),
            log_time_ns=stamp.host_utc_ns,
            sequence=sequence,
            message_encoding=RAW_ENCODING,
        )

    def tick(self, stamp: Stamp, sequence: int, final: bool = False) -> None:
        obj: dict[str, Any] = {"host_mono_ns": stamp.host_mono_ns, "host_utc_ns": stamp.host_utc_ns}
        if final:
            obj["final"] = True
        self.mcap.write_json(
            TICK_TOPIC, "cslam.Tick", obj, log_time_ns=stamp.host_utc_ns, sequence=sequence
        )

    def link(self, event: dict[str, Any], stamp: Stamp, sequence: int) -> None:
        """A link event as ``link_event_json`` gives it; the stamps are added."""
        self.mcap.write_json(
            LINK_TOPIC,
            "cslam.LinkEvent",
            {**event, "host_mono_ns": stamp.host_mono_ns, "host_utc_ns": stamp.host_utc_ns},
            log_time_ns=stamp.host_utc_ns,
            sequence=sequence,
        )

    # --- decoded sensor data -------------------------------------------------------------

    def messages(self, sensor: str, messages: Sequence[Message]) -> None:
        """A read's decoded messages (lidar turns go to :meth:`cloud` first)."""
        for msg in messages:
            if isinstance(msg, (GpsFix, LaserScan)) or not self.record_decoded:
                self._view(sensor, msg)
            else:  # a FOG read in rate mode: a few frames, nothing but the batch to record
                self._batch(sensor, msg)

    def imu_batch(self, sensor: str, batch: ImuBatch) -> None:
        """A high-rate IMU read, batched like :meth:`messages` batches (whole reads, so a
        record may pass _BATCH_MAX frames by less than one read) into the same record."""
        if not len(batch) or not self.record_decoded:
            return
        if sensor in self._batches:
            self._flush_batch(sensor)
        pending = self._imu_batches.get(sensor)
        if pending is not None and (
            pending[3] >= _BATCH_MAX or batch.host_mono_ns - pending[0] >= _BATCH_NS
        ):
            self._flush_imu_batch(sensor)
            pending = None
        if pending is None:
            self._imu_batches[sensor] = (batch.host_mono_ns, batch.host_utc_ns, [batch], len(batch))
        else:
            pending[2].append(batch)
            self._imu_batches[sensor] = (
                pending[0],
                pending[1],
                pending[2],
                pending[3] + len(batch),
            )

    def cloud(self, sensor: str, cloud: PointCloud) -> None:
        """A lidar turn as ``foxglove.PointCloud`` on ``/cloud/<sensor>``, at most at
        ``point_cloud_hz`` (the first turn, then one per period)."""
        rate = self.point_cloud_hz
        if rate <= 0:
            return
        due = self._next_cloud_ns.get(sensor)
        if due is not None and cloud.host_mono_ns < due:
            return
        self._next_cloud_ns[sensor] = cloud.host_mono_ns + int(1e9 / rate)
        xyzi = np.column_stack([cloud.x_m, cloud.y_m, cloud.z_m, cloud.intensity])
        pub_ns = cloud.device_ns if cloud.device_ns is not None else cloud.host_utc_ns
        self.mcap.write_view(
            f"/cloud/{sensor}",
            "foxglove.PointCloud",
            fx.point_cloud(cloud.host_utc_ns, sensor, xyzi),
            log_time_ns=cloud.host_utc_ns,
            publish_time_ns=pub_ns,
        )

    # --- what the core decided -----------------------------------------------------------

    def estimate(self, est: EstimateOut) -> None:
        """A publication: on ``/estimate`` always; the timer's (no trigger) also on the
        Foxglove views ``/pose`` and ``/tf``, which are for a person looking at the run."""
        log_ns = est.host_utc_ns
        self.mcap.write(
            "/estimate",
            ESTIMATE_SCHEMA_NAME,
            encode_estimate(est),
            log_time_ns=log_ns,
            message_encoding="protobuf",
        )
        if est.trigger_sensor:
            return
        self.mcap.write_view(
            "/pose",
            "foxglove.PoseInFrame",
            fx.pose_in_frame(log_ns, _FRAME, *est.pose),
            log_time_ns=log_ns,
        )
        self.mcap.write_view(
            "/tf",
            "foxglove.FrameTransform",
            fx.frame_transform(log_ns, _FRAME, "base_link", *est.pose),
            log_time_ns=log_ns,
        )

    def feature_map(
        self, stamp: Stamp, submap: int, features: list[tuple[float, float, list[list[float]]]]
    ) -> None:
        """The current sub-map's features in the plane, with their covariance ellipses."""
        self.mcap.write_view(
            "/map",
            "foxglove.SceneUpdate",
            fx.scene_update_features(stamp.host_utc_ns, _FRAME, f"submap{submap}", features),
            log_time_ns=stamp.host_utc_ns,
        )

    def submap_closed(self, closed: ClosedSubmap, stamp: Stamp) -> None:
        self.mcap.write_json(
            "/submap/closed", "cslam.Message", closed.as_dict(), log_time_ns=stamp.host_utc_ns
        )

    def log(self, stamp: Stamp, level: int, text: str) -> None:
        """A ``foxglove.Log`` line (level 1 debug .. 5 fatal)."""
        self.mcap.write_view(
            "/log",
            "foxglove.Log",
            fx.log_message(stamp.host_utc_ns, level, text, self.name),
            log_time_ns=stamp.host_utc_ns,
        )

    def health(self, snapshot: dict[str, Any], stamp: Stamp) -> None:
        self.mcap.write_json(
            "/health", "cslam.Health", jsonable(snapshot), log_time_ns=stamp.host_utc_ns
        )

    def after_tick(self, now_mono_ns: int) -> None:
        """Close the batches that are old enough; let the writer flush by its interval."""
        self._flush_batches(now_mono_ns)
        self.mcap.maybe_flush(now_mono_ns)

    def finish(self) -> None:
        """End of input: every open batch out (the file is closed by its owner)."""
        self._flush_batches(0, force=True)

    # --- internals -------------------------------------------------------------------------

    def _view(self, sensor: str, msg: Message) -> None:
        # Scans are recorded as their Foxglove views (which hold the decoded ranges); a
        # second copy of 500-1 000 numbers per scan would double the cost.
        log_ns = msg.host_utc_ns
        pub_ns = msg.device_ns if msg.device_ns is not None else log_ns
        if self.record_decoded and not isinstance(msg, LaserScan):
            self._batch(sensor, msg)
        if isinstance(msg, GpsFix) and msg.lat_deg is not None and msg.lon_deg is not None:
            self.mcap.write_view(
                f"/gps/{sensor}",
                "foxglove.LocationFix",
                fx.location_fix(
                    pub_ns,
                    sensor,
                    msg.lat_deg,
                    msg.lon_deg,
                    msg.alt_msl_m,
                    msg.std_east_m,
                    msg.std_north_m,
                    msg.std_up_m,
                ),
                log_time_ns=log_ns,
                publish_time_ns=pub_ns,
            )
        elif isinstance(msg, LaserScan):
            self.mcap.write_view(
                f"/laser/{sensor}",
                "foxglove.LaserScan",
                fx.laser_scan(
                    log_ns, sensor, msg.angle_start_rad, msg.angle_increment_rad, msg.ranges_m
                ),
                log_time_ns=log_ns,
                publish_time_ns=pub_ns,
            )

    def _batch(self, sensor: str, msg: Message) -> None:
        # Decoded messages go out in batches of one type per sensor, column-wise (field ->
        # list of values), closed every _BATCH_NS or _BATCH_MAX messages.
        batch = self._batches.get(sensor)
        if batch is not None and (
            type(batch[0]) is not type(msg)
            or len(batch) >= _BATCH_MAX
            or msg.host_mono_ns - batch[0].host_mono_ns >= _BATCH_NS
        ):
            self._flush_batch(sensor)
            batch = None
        if batch is None:
            self._batches[sensor] = [msg]
        else:
            batch.append(msg)

    def _flush_imu_batch(self, sensor: str) -> None:
        pending = self._imu_batches.pop(sensor, None)
        if pending is None:
            return
        _, log_ns, reads, _ = pending
        self.mcap.write(
            f"/sensors/{sensor}",
            IMU_SCHEMA_NAME,
            encode_imu_batches(sensor, reads),
            log_time_ns=log_ns,
            publish_time_ns=log_ns,
            message_encoding="protobuf",
        )

    def _flush_batch(self, sensor: str) -> None:
        self._flush_imu_batch(sensor)
        batch = self._batches.pop(sensor, None)
        if not batch:
            return
        names = field_names(type(batch[0]))
        columns = {n: [getattr(m, n) for m in batch] for n in names if n != "sensor"}
        obj = {"type": type(batch[0]).__name__, "sensor": sensor, "count": len(batch)}
        first = batch[0]
        log_ns = first.host_utc_ns
        pub_ns = first.device_ns if first.device_ns is not None else log_ns
        self.mcap.write(
            f"/sensors/{sensor}",
            "cslam.MessageBatch",
            batch_json(obj, columns).encode(),
            log_time_ns=log_ns,
            publish_time_ns=pub_ns,
        )

    def _flush_batches(self, now_mono_ns: int, force: bool = False) -> None:
        for sensor, pending in list(self._imu_batches.items()):
            if force or now_mono_ns - pending[0] >= _BATCH_NS:
                self._flush_imu_batch(sensor)
        for sensor, batch in list(self._batches.items()):
            if force or now_mono_ns - batch[0].host_mono_ns >= _BATCH_NS:
                self._flush_batch(sensor)
