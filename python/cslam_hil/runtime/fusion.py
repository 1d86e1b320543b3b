"""The fusion loop's core: a deterministic state machine fed by stamped events.

Every input of the daemon is one of three events, each carrying the host stamps read by
the runtime clock when it happened:

- ``on_data(sensor, bytes, stamp)``: a chunk arrived from a sensor's transport;
- ``on_connection(sensor, connected, stamp)``: a transport opened or lost its link;
- ``on_tick(stamp)``: the periodic housekeeping tick (reorder-buffer release by timeout,
  health timeouts, pose publication at the configured rate, sub-map policy).

The core records every data and connection event (the raw channel ``/raw/<sensor>``, with
the bytes, their stamps and a global event sequence number, see recording/rawchunk.py) and
every tick that changed anything (``/cslam/tick``), so replaying the recorded events in
sequence order through a new core (``cslam-hil replay``) reproduces every decision and
every float. Nothing here reads a clock except for the optional latency measurement, which
never feeds back into the state.

Per data event: bytes -> the sensor's decoder (the drivers' format registry) -> messages
stamped with the chunk's arrival -> health -> decoded-message and Foxglove records -> the
reorder buffer (by measurement time = arrival - the sensor's latency, or the device's own
stamp mapped onto the host clock, runtime/device_clock.py) -> released messages
-> the estimator -> publication right after absolute updates (configurable) -> outputs.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from cslam_drivers.fog.protocol import (
    KvhConfig,
    KvhDecoder,
    KvhFrames,
    KvhOutput,
    kvh_columns_json,
)
from cslam_drivers.formats import decoder_for
from cslam_drivers.framing import StreamDecoder
from cslam_drivers.laser.velodyne import VelodyneDecoder
from cslam_hil.config import BoatConfig, SensorConfig
from cslam_hil.messages import (
    ClosedSubmap,
    GpsErrorEstimate,
    GpsFix,
    ImuSample,
    LaserScan,
    Message,
    PointCloud,
    Stamp,
)
from cslam_hil.recording import McapRecorder
from cslam_hil.recording import schemas as fx
from cslam_hil.recording.rawchunk import RAW_ENCODING, encode_raw
from cslam_hil.runtime.device_clock import DeviceClock
from cslam_hil.runtime.estimator import Applied, VehicleEstimator, slice_cloud
from cslam_hil.runtime.health import HealthChange, HealthMonitor, SensorState
from cslam_hil.runtime.reorder_buffer import ReorderBuffer, ReorderOptions

__all__ = ["LINK_TOPIC", "EstimateOut", "FusionCore", "Output", "message_to_json"]

TICK_TOPIC = "/cslam/tick"
LINK_TOPIC = "/link/in"
RAW_PREFIX = "/raw/"
_STATUS_PERIOD_NS = 1_000_000_000
_BATCH_NS = 100_000_000
_BATCH_MAX = 200
_ENCODE_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


@dataclass(frozen=True, slots=True)
class EstimateOut:
    """One published estimate, in the local tangent plane (ENU, body FLU)."""

    time_ns: int  # measurement time the filter is at (host monotonic scale)
    host_utc_ns: int  # UTC of the event that produced it
    pose: tuple[float, float, float]  # x east, y north, yaw ccw from east
    covariance: tuple[float, ...]  # 3x3 row-major
    velocity_body_mps: tuple[float, float]
    yaw_rate_radps: float
    degraded: bool
    submap: int
    trigger_sensor: str
    trigger_mono_ns: int | None  # arrival of the measurement that caused it (latency)


class Output(Protocol):
    """Where estimates and status go besides the recording (MAVLink to the autopilot)."""

    def publish(self, estimate: EstimateOut) -> None: ...

    def status(self, severity: int, text: str, host_mono_ns: int) -> None: ...

    def tick(self, host_mono_ns: int, degraded: bool) -> None: ...


def _jsonable(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return [v if math.isfinite(v) else None for v in value.tolist()]
        return value.tolist()
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return str(value)


def _ranges_json(ranges: Any) -> list[float | None]:
    # Millimetres are the scanners' resolution; short decimals also encode much faster.
    a = np.round(np.asarray(ranges, dtype=np.float64), 4)
    out: list[float | None] = a.tolist()
    if not np.isfinite(a).all():
        out = [v if v - v == 0.0 else None for v in a.tolist()]
    return out


_SPACE, _COMMA, _DOT, _ZERO = 32, 44, 46, 48
_MAX_TENTHS_MM = 10**15  # 100 km: beyond it (or negative) the general path


def ranges_json_text(ranges: Any) -> str:
    """``_ranges_json(ranges)`` as JSON text, built with array operations.

    The numbers are written as fixed-width decimals with four places (``"  5.1230"``,
    JSON allows the padding), which parse to exactly the floats ``_ranges_json`` gives
    (``round(r * 1e4) / 1e4`` is the double nearest the decimal); non-finite ranges are
    ``null``. Encoding a 541-beam scan this way costs a few percent of ``json``'s
    shortest-repr conversion of every float, the largest single cost of a 25 Hz scanner.
    Negative, negative-zero and huge values take the general path.
    """
    a = np.asarray(ranges, dtype=np.float64).reshape(-1)
    n = a.shape[0]
    finite = np.isfinite(a)
    q = np.rint(np.where(finite, a, 0.0) * 1e4)
    if n == 0 or np.signbit(a[finite]).any() or q.max() >= _MAX_TENTHS_MM:
        return json.dumps(_ranges_json(a), separators=(",", ":"), allow_nan=False)
    qi = q.astype(np.int64)
    whole, tenths_mm = np.divmod(qi, 10_000)
    top = int(whole.max())
    if top >= 10_000:
        return _ranges_text_digits(qi, finite)
    # Ranges below 10 km: "  12." and "3456," looked up as text for the integer part and
    # the four places, one copy per beam and field (a structured array of two strings).
    digits = len(str(top))
    width = digits + 5
    rows = np.empty(n, dtype=[("whole", f"S{digits + 1}"), ("places", "S5")])
    rows["whole"] = _whole_table(digits)[whole]
    rows["places"] = _PLACES[tenths_mm]
    if not finite.all():
        text = rows.view(np.uint8).reshape(n, width + 1)
        text[~finite, :width] = np.frombuffer(b"null".rjust(width), dtype=np.uint8)
    return "[" + rows.tobytes()[:-1].decode("ascii") + "]"


_PLACES = np.array([f"{i:04d},".encode() for i in range(10_000)], dtype="S5")
_WHOLE: dict[int, Any] = {}


def _whole_table(digits: int) -> Any:
    """``"  0."`` .. ``"999."`` for ``digits`` 3: integer parts right-aligned, with the dot."""
    table = _WHOLE.get(digits)
    if table is None:
        table = _WHOLE[digits] = np.array(
            [f"{i:{digits}d}.".encode() for i in range(10**digits)], dtype=f"S{digits + 1}"
        )
    return table


def _ranges_text_digits(qi: Any, finite: Any) -> str:
    """``ranges_json_text`` for ranges in tenths of a millimetre ``qi`` (>= 0), digit by
    digit: the general path, for ranges of 10 km and more (and the reference of the
    table lookups in tests)."""
    n = qi.shape[0]
    digits = len(str(int(qi.max()) // 10_000))
    width = max(digits + 5, 4)  # "null" fits
    # Every digit at once: qi // 10^p % 10 for the integer digits then the four places.
    powers = 10 ** np.arange(digits + 3, -1, -1, dtype=np.int64)
    d = (qi[:, None] // powers % 10).astype(np.uint8) + np.uint8(_ZERO)
    # Leading zeros of the integer part blank; the units digit always shown.
    shown = qi[:, None] >= np.where(powers > 10_000, powers, 0)[:digits]
    d[:, :digits][~shown] = _SPACE
    buf = np.full((n, width + 1), _SPACE, dtype=np.uint8)
    lead = width - (digits + 5)
    buf[:, lead : lead + digits] = d[:, :digits]
    buf[:, lead + digits] = _DOT
    buf[:, lead + digits + 1 : width] = d[:, digits:]
    buf[:, width] = _COMMA
    if not finite.all():
        buf[~finite, :width] = np.frombuffer(b"null".rjust(width), dtype=np.uint8)
    return "[" + buf.reshape(-1)[:-1].tobytes().decode("ascii") + "]"


def _device_stamp(m: Message) -> int | None:
    """The stamp a device put on a message, on one scale per sensor: a GNSS sentence's
    UTC time of day (fixes and error estimates of an epoch share it; the date comes only
    with some sentences, and the wrap at midnight is a clock jump to the mapping),
    otherwise ``device_ns``."""
    if isinstance(m, (GpsFix, GpsErrorEstimate)) and m.time_of_day_ns is not None:
        return m.time_of_day_ns
    return m.device_ns


def _is_delta_imu(m: Message) -> bool:
    return isinstance(m, ImuSample) and m.delta_angle_rad is not None


def _merge_delta_imu(frames: list[Message]) -> Message:
    # The frames of one read, as one sample: the summed delta angles over the summed
    # periods (the rotation integral is kept exactly; the filter sees the read's mean rate
    # instead of each frame's, a few ms of zero-order hold at the FOG's noise level).
    # Built field by field: dataclasses.replace walks fields() on every call, at 100 reads
    # a second a visible cost; the sums are in frame order as before (same floats).
    dx = dy = dz = 0.0
    vx = vy = vz = True
    missed = 0
    count = 0
    last: ImuSample | None = None
    for m in frames:
        if not isinstance(m, ImuSample):
            continue
        last = m
        count += 1
        missed += m.missed_before
        gv = m.gyro_valid
        vx, vy, vz = vx and gv[0], vy and gv[1], vz and gv[2]
        d = m.delta_angle_rad
        if d is not None:
            dx += d[0]
            dy += d[1]
            dz += d[2]
    assert last is not None
    return ImuSample(
        host_mono_ns=last.host_mono_ns,
        host_utc_ns=last.host_utc_ns,
        device_ns=last.device_ns,
        sensor=last.sensor,
        angular_rate_radps=last.angular_rate_radps,
        delta_angle_rad=(dx, dy, dz),
        acceleration_mps2=last.acceleration_mps2,
        gyro_valid=(bool(vx), bool(vy), bool(vz)),
        accel_valid=last.accel_valid,
        status=last.status,
        sequence=last.sequence,
        missed_before=missed + count - 1,
        temperature_c=last.temperature_c,
        source=last.source,
    )


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _decoder(s: SensorConfig) -> StreamDecoder:
    """The sensor's decoder, set up as the configuration says the device is."""
    if s.format == "kvh":
        output = KvhOutput.RATE if s.kvh_output == "rate" else KvhOutput.DELTA_ANGLE
        return KvhDecoder(KvhConfig(output=output))
    if s.format == "velodyne":
        # One cloud per turn (the estimator's horizontal slice of it is one scan): a cloud
        # per packet is a 5 degree wedge, 754 laser updates and estimates a second.
        return VelodyneDecoder(per_revolution=True)
    return decoder_for(s.format)


def _field_names(cls: type) -> tuple[str, ...]:
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
    return names


_PLAIN = (bool, int, str, type(None))


def message_to_json(msg: Message, sensor: str = "") -> dict[str, Any]:
    """A decoded message as JSON: its fields plus its type name (NaN/inf -> null)."""
    out: dict[str, Any] = {"type": type(msg).__name__}
    for name in _field_names(type(msg)):
        value = getattr(msg, name)
        if isinstance(value, _PLAIN):
            out[name] = value
        elif isinstance(value, float):
            out[name] = value if value - value == 0.0 else None
        else:
            out[name] = _jsonable(value)
    if sensor:
        out["sensor"] = sensor
    return out


def _enum_value(value: object) -> object:
    if isinstance(value, enum.Enum):
        return value.value
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


# Enums (a DVL's frame, a heading's reference) as their values within the encoder's one
# pass; before, every batch holding one failed and was converted value by value.
_ENCODE_BATCH_JSON = json.JSONEncoder(
    separators=(",", ":"), allow_nan=False, default=_enum_value
).encode


def batch_json(obj: dict[str, Any], columns: dict[str, list[Any]]) -> str:
    """A decoded batch record ``{**obj, "fields": columns}`` as JSON text: what the careful
    conversion (``_jsonable`` of every value: NaN -> null, arrays -> lists, enums -> their
    values) gives, taking the encoder's one pass when it can (no NaN, no arrays)."""
    try:
        return _ENCODE_BATCH_JSON({**obj, "fields": columns})
    except (TypeError, ValueError):  # arrays, NaN: the careful conversion
        return json.dumps(
            {**obj, "fields": {n: [_jsonable(v) for v in c] for n, c in columns.items()}},
            separators=(",", ":"),
            allow_nan=False,
        )


@dataclass(slots=True)
class CoreStats:
    events: int = 0
    ticks_recorded: int = 0
    messages: int = 0
    released: int = 0
    late_clamped: int = 0
    late_dropped: int = 0
    publishes: int = 0
    submaps_closed: int = 0
    applied: dict[str, int] = field(default_factory=dict)


class FusionCore:
    """See the module docstring."""

    def __init__(
        self,
        cfg: BoatConfig,
        recorder: McapRecorder | None = None,
        outputs: Sequence[Output] = (),
        latency_clock: Callable[[], int] | None = None,
    ) -> None:
        self.cfg = cfg
        self.recorder = recorder
        self.outputs = list(outputs)
        self.latency_clock = latency_clock
        self.latencies_ns: dict[str, list[int]] = {}
        self.decoders = {name: _decoder(s) for name, s in cfg.sensors.items()}
        self._latency_ns = {n: int(s.latency_ms * 1e6) for n, s in cfg.sensors.items()}
        # Sensors timed by their own clock (time_source = "device").
        self.clocks: dict[str, DeviceClock] = {
            n: DeviceClock(int(s.clock_window_s * 1e9), int(s.clock_jump_ms * 1e6))
            for n, s in cfg.sensors.items()
            if s.time_source == "device"
        }
        self._spacing_ns = {
            n: int(1e9 / s.rate_hz) if s.rate_hz > 0 else 0 for n, s in cfg.sensors.items()
        }
        self.reorder: ReorderBuffer[Message] = ReorderBuffer(
            {n: int(s.max_delay_ms * 1e6) for n, s in cfg.sensors.items()},
            ReorderOptions(
                max_wait_ns=int(cfg.reorder.max_wait_ms * 1e6),
                late_tolerance_ns=int(cfg.reorder.late_tolerance_ms * 1e6),
            ),
        )
        self.health = HealthMonitor(
            {n: (s.role, int(s.timeout_s * 1e9)) for n, s in cfg.sensors.items()}
        )
        self.estimator = VehicleEstimator(cfg)
        self.stats = CoreStats()
        # Who else hears of a closed sub-map (the fleet link sends it) and what else goes
        # into /health (the link's counters): neither feeds back into the state.
        self.submap_listeners: list[Callable[[ClosedSubmap], None]] = []
        self.health_extras: dict[str, Callable[[], Any]] = {}
        self._seq = 0
        self._publish_period_ns = int(1e9 / cfg.outputs.pose_rate_hz)
        self._next_publish_ns: int | None = None
        self._next_status_ns: int | None = None
        self._record_decoded = cfg.outputs.mcap.record_decoded
        self._frame = "enu"
        self._started = False
        self._batches: dict[str, list[Message]] = {}
        # KVH reads batched as columns (see _batch_frames): first frame's stamps, the
        # reads' column dicts, the frame count.
        self._frame_batches: dict[str, tuple[int, int, list[KvhFrames], int]] = {}
        self._next_cloud_ns: dict[str, int] = {}  # per lidar: earliest next cloud view

    # --- events ----------------------------------------------------------------------------

    def on_data(self, sensor: str, data: bytes, stamp: Stamp) -> None:
        seq = self._next_seq()
        self._start(stamp)
        if self.recorder is not None:
            self.recorder.write(
                RAW_PREFIX + sensor,
                "",
                encode_raw("data", stamp.host_mono_ns, stamp.host_utc_ns, data),
                log_time_ns=stamp.host_utc_ns,
                sequence=seq,
                message_encoding=RAW_ENCODING,
            )
        self.health.on_bytes(sensor, len(data), stamp.host_mono_ns)
        decoder = self.decoders[sensor]
        spacing = self._spacing_ns[sensor]
        if (
            spacing
            and isinstance(decoder, KvhDecoder)
            and decoder.config.output is KvhOutput.DELTA_ANGLE
        ):
            # A 1 kHz FOG: the read's frames merged without per-frame message objects.
            self._on_kvh(sensor, decoder, decoder.feed_frames(data, stamp), spacing, stamp)
            return
        messages = decoder.feed(data, stamp)
        if any(isinstance(m, PointCloud) for m in messages):
            # A lidar turn becomes its horizontal slice once, here: the estimator extracts
            # features from it and the recording shows it (the raw packets keep the cloud,
            # and a turn now and then is recorded as a cloud view).
            for m in messages:
                if isinstance(m, PointCloud):
                    self._record_cloud(sensor, m)
            messages = [slice_cloud(m) if isinstance(m, PointCloud) else m for m in messages]
        self.health.on_decoder_stats(sensor, decoder.stats)
        # The estimate first, the records after: what an autopilot waits for leaves before
        # the (slower) JSON views of the same data are written. Messages keep the decoder's
        # empty ``sensor`` field; the sensor travels beside them (copying frozen messages
        # to set it costs more than all of the filter's input handling).
        inputs = messages
        if spacing and len(messages) > 1 and all(_is_delta_imu(m) for m in messages):
            inputs = [_merge_delta_imu(messages)]
            spacing *= len(messages)  # one input standing for the whole read
        self.stats.messages += len(messages)
        self._feed_inputs(sensor, inputs, spacing, stamp)
        if self.recorder is not None:
            for msg in messages:
                if isinstance(msg, (GpsFix, LaserScan)) or not self._record_decoded:
                    self._record_message(sensor, msg)
                else:  # a FOG read: ten frames, nothing but the decoded batch to record
                    self._batch(sensor, msg)

    def _on_kvh(
        self, sensor: str, decoder: KvhDecoder, frames: KvhFrames, spacing: int, stamp: Stamp
    ) -> None:
        # Same decisions as the generic path with the frames merged by _merge_delta_imu
        # (KvhFrames.merged gives the same floats); the frames are recorded as columns.
        self.health.on_decoder_stats(sensor, decoder.stats)
        n = len(frames)
        self.stats.messages += n
        self._feed_inputs(sensor, [frames.merged()] if n else [], spacing * max(n, 1), stamp)
        if n and self.recorder is not None and self._record_decoded:
            self._batch_frames(sensor, frames)

    def _feed_inputs(
        self, sensor: str, inputs: Sequence[Message], spacing: int, stamp: Stamp
    ) -> None:
        n = len(inputs)
        clock = self.clocks.get(sensor)  # None: timed by arrival (the 1 kHz FOG's case)
        for i, msg in enumerate(inputs):
            self.health.on_message(sensor, stamp.host_mono_ns)
            # Frames that arrived in one read were measured one sample period apart, the
            # last one just before the read returned (the nominal rate de-jitters a sensor
            # without its own clock, like the KVH).
            t = msg.host_mono_ns - self._latency_ns[sensor] - (n - 1 - i) * spacing
            if clock is not None:
                # The device's stamp on the host clock (see device_clock.py), when it has one
                # and it agrees with the mapping; the arrival otherwise.
                device_ns = _device_stamp(msg)
                mapped = None if device_ns is None else clock.to_host(msg.host_mono_ns, device_ns)
                if mapped is not None:
                    t = mapped - self._latency_ns[sensor]
            for late in self.reorder.push(sensor, t, msg.host_mono_ns, msg):
                self.stats.late_clamped += 1
                self._apply(late.sensor, late.time_ns, late.item, stamp)
        self.stats.late_dropped = self.reorder.stats.late_dropped
        for r in self.reorder.pop_ready(stamp.host_mono_ns):
            self._apply(r.sensor, r.time_ns, r.item, stamp)

    def on_connection(self, sensor: str, connected: bool, stamp: Stamp) -> None:
        seq = self._next_seq()
        self._start(stamp)
        if self.recorder is not None:
            self.recorder.write(
                RAW_PREFIX + sensor,
                "",
                encode_raw("open" if connected else "close", stamp.host_mono_ns, stamp.host_utc_ns),
                log_time_ns=stamp.host_utc_ns,
                sequence=seq,
                message_encoding=RAW_ENCODING,
            )
        if connected:
            self.health.on_connect(sensor, stamp.host_mono_ns)
        else:
            self.health.on_disconnect(sensor, stamp.host_mono_ns)
        self.reorder.set_live(sensor, connected)

    def on_tick(self, stamp: Stamp) -> bool:
        """Housekeeping; returns True when it changed anything (and was recorded)."""
        seq = self._next_seq()
        first = not self._started
        self._start(stamp)
        now = stamp.host_mono_ns
        did = first
        for change in self.health.evaluate(now):
            did = True
            self._health_change(change, stamp)
        for name, s in self.health.sensors.items():
            # Sensors that stopped delivering must not hold the others in the buffer.
            live = s.connected and s.state is not SensorState.SILENT
            self.reorder.set_live(name, live)
        for r in self.reorder.pop_ready(now):
            did = True
            self._apply(r.sensor, r.time_ns, r.item, stamp)
        if self.estimator.anchored:
            t = self.estimator.time_ns
            assert t is not None
            closed = self.estimator.maybe_close_submap(t)
            if closed is not None:
                did = True
                self._submap_closed(closed, stamp)
        if self._next_publish_ns is None or now >= self._next_publish_ns:
            # The timer moving is a change too: the tick is recorded so a replay keeps it.
            did = True
            self._next_publish_ns = now + self._publish_period_ns
            if self.estimator.anchored:
                self._publish(stamp, "", None)
        if self._next_status_ns is None or now >= self._next_status_ns:
            self._next_status_ns = now + _STATUS_PERIOD_NS
            did = True
            self._status(stamp)
            if self.recorder is not None and self.estimator.anchored:
                self._record_map(stamp)
        for out in self.outputs:
            out.tick(now, self.health.degraded)
        if did and self.recorder is not None:
            self.stats.ticks_recorded += 1
            self.recorder.write_json(
                TICK_TOPIC,
                "cslam.Tick",
                {"host_mono_ns": stamp.host_mono_ns, "host_utc_ns": stamp.host_utc_ns},
                log_time_ns=stamp.host_utc_ns,
                sequence=seq,
            )
        if self.recorder is not None:
            self._flush_batches(now)
            self.recorder.maybe_flush(now)
        return did

    def on_link(self, event: dict[str, Any], stamp: Stamp) -> ClosedSubmap | None:
        """A message from the fleet link (the fusion node), applied at once and recorded on
        ``/link/in`` with its sequence number, so a replay applies it at the same point of
        the event stream (or leaves all of them out: the same data as a single boat).

        - ``{"kind": "close_submap"}``: close the current sub-map now (CLSF fusion time);
          the closed sub-map is returned (and recorded on ``/submap/closed``).
        - ``{"kind": "origin", "submap": k, "origin": [x, y, yaw], "covariance": [9]}``:
          the fused estimate of sub-map ``k``'s origin replaces the boat's own; ignored
          (and logged) when ``k`` is no longer the current sub-map.
        """
        seq = self._next_seq()
        self._start(stamp)
        if self.recorder is not None:
            self.recorder.write_json(
                LINK_TOPIC,
                "cslam.LinkEvent",
                {**event, "host_mono_ns": stamp.host_mono_ns, "host_utc_ns": stamp.host_utc_ns},
                log_time_ns=stamp.host_utc_ns,
                sequence=seq,
            )
        kind = event.get("kind")
        est = self.estimator
        if kind == "close_submap":
            if not est.anchored:
                self._log(stamp, 4, "link: sub-map close asked before the first sub-map")
                return None
            t = est.time_ns
            assert t is not None
            closed = est.close_submap(t, "fusion")
            self._submap_closed(closed, stamp)
            return closed
        if kind == "origin":
            if event.get("submap") != est.submap_sequence or not est.anchored:
                self._log(stamp, 4, f"link: origin for sub-map {event.get('submap')} ignored")
                return None
            origin = np.asarray(event["origin"], dtype=np.float64).reshape(3)
            cov = np.asarray(event["covariance"], dtype=np.float64).reshape(3, 3)
            est.set_origin(origin, cov)
            return None
        raise ValueError(f"unknown link event kind {kind!r}")

    def finish(self, stamp: Stamp) -> None:
        """End of input: release what the buffer holds and publish a last estimate.

        Recorded as a tick marked ``final`` so that a replay ends the same way.
        """
        seq = self._next_seq()
        if self.recorder is not None:
            self.recorder.write_json(
                TICK_TOPIC,
                "cslam.Tick",
                {
                    "host_mono_ns": stamp.host_mono_ns,
                    "host_utc_ns": stamp.host_utc_ns,
                    "final": True,
                },
                log_time_ns=stamp.host_utc_ns,
                sequence=seq,
            )
        for r in self.reorder.flush():
            self._apply(r.sensor, r.time_ns, r.item, stamp)
        if self.estimator.anchored:
            self._publish(stamp, "", None)
        self._flush_batches(stamp.host_mono_ns, force=True)

    # --- internals -------------------------------------------------------------------------

    def _next_seq(self) -> int:
        self._seq += 1
        self.stats.events += 1
        return self._seq

    def _start(self, stamp: Stamp) -> None:
        if not self._started:
            self._started = True
            self.health.evaluate(stamp.host_mono_ns)  # starts the never-heard timeouts

    def _apply(self, sensor: str, t_ns: int, msg: Message, stamp: Stamp) -> None:
        self.stats.released += 1
        applied: Applied = self.estimator.apply(sensor, t_ns, msg)
        self.stats.applied[applied.kind] = self.stats.applied.get(applied.kind, 0) + 1
        if applied.absolute and self.cfg.outputs.publish_on_update and self.estimator.anchored:
            self._publish(stamp, sensor, msg.host_mono_ns)

    def _publish(self, stamp: Stamp, trigger: str, trigger_mono_ns: int | None) -> None:
        pose, cov = self.estimator.global_pose()
        t = self.estimator.time_ns
        assert t is not None
        # tolist() gives the same Python floats as float() per element, in one call.
        px, py, pyaw = pose.tolist()
        est = EstimateOut(
            time_ns=t,
            host_utc_ns=stamp.host_utc_ns,
            pose=(px, py, pyaw),
            covariance=tuple(cov.reshape(-1).tolist()),
            velocity_body_mps=self.estimator.velocity_body_mps,
            yaw_rate_radps=self.estimator.yaw_rate_radps,
            degraded=self.health.degraded,
            submap=self.estimator.submap_sequence,
            trigger_sensor=trigger,
            trigger_mono_ns=trigger_mono_ns,
        )
        self.stats.publishes += 1
        for out in self.outputs:
            out.publish(est)
        if self.latency_clock is not None and trigger_mono_ns is not None:
            self.latencies_ns.setdefault(trigger, []).append(self.latency_clock() - trigger_mono_ns)
        if self.recorder is None:
            return
        log_ns = stamp.host_utc_ns
        ekf = self.estimator.ekf
        assert ekf is not None
        self.recorder.write_json(
            "/estimate",
            "cslam.Estimate",
            {
                "time_ns": t,
                # The same instant on the UTC scale (scoring against GNSS or truth).
                "time_utc_ns": stamp.host_utc_ns - (stamp.host_mono_ns - t),
                "submap": est.submap,
                "pose_local": ekf.pose.tolist(),
                "covariance_local": ekf.pose_covariance.reshape(-1).tolist(),
                "pose_global": list(est.pose),
                "covariance_pose": list(est.covariance),
                "origin": np.asarray(self.estimator.origin, dtype=np.float64).tolist(),
                "num_features": ekf.num_features,
                "velocity_body_mps": list(est.velocity_body_mps),
                "degraded": est.degraded,
                "trigger": trigger,
            },
            log_time_ns=log_ns,
        )
        if trigger:
            # The Foxglove views are for a person looking at the run: at the configured
            # pose rate (the timer's publications) only. /estimate keeps every publication.
            return
        self.recorder.write_json(
            "/pose",
            "foxglove.PoseInFrame",
            fx.pose_in_frame(log_ns, self._frame, *est.pose),
            log_time_ns=log_ns,
        )
        self.recorder.write_json(
            "/tf",
            "foxglove.FrameTransform",
            fx.frame_transform(log_ns, self._frame, "base_link", *est.pose),
            log_time_ns=log_ns,
        )

    def _record_message(self, sensor: str, msg: Message) -> None:
        rec = self.recorder
        if rec is None:
            return
        log_ns = msg.host_utc_ns
        pub_ns = msg.device_ns if msg.device_ns is not None else log_ns
        # Scans are recorded as their Foxglove views (which hold the decoded ranges); a
        # second JSON copy of 500-1 000 numbers per scan would double the cost.
        if self._record_decoded and not isinstance(msg, LaserScan):
            self._batch(sensor, msg)
        if isinstance(msg, GpsFix) and msg.lat_deg is not None and msg.lon_deg is not None:
            rec.write_json(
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
            n = int(msg.ranges_m.shape[0])
            head = _ENCODE_JSON(
                {
                    "timestamp": fx.time_json(log_ns),
                    "frame_id": sensor,
                    "pose": fx.pose_in_frame(0, "", 0.0, 0.0, 0.0)["pose"],
                    "start_angle": msg.angle_start_rad,
                    "end_angle": msg.angle_start_rad + msg.angle_increment_rad * max(n - 1, 0),
                }
            )
            # The ranges are spliced in as text (see ranges_json_text): same JSON object.
            text = f'{head[:-1]},"ranges":{ranges_json_text(msg.ranges_m)},"intensities":[]}}'
            rec.write(
                f"/laser/{sensor}",
                "foxglove.LaserScan",
                text.encode(),
                log_time_ns=log_ns,
                publish_time_ns=pub_ns,
            )

    def _record_cloud(self, sensor: str, cloud: PointCloud) -> None:
        """A lidar turn as ``foxglove.PointCloud`` on ``/cloud/<sensor>``, at most at
        ``outputs.mcap.point_cloud_hz`` (the first turn, then one per period)."""
        rate = self.cfg.outputs.mcap.point_cloud_hz
        if self.recorder is None or rate <= 0:
            return
        due = self._next_cloud_ns.get(sensor)
        if due is not None and cloud.host_mono_ns < due:
            return
        self._next_cloud_ns[sensor] = cloud.host_mono_ns + int(1e9 / rate)
        xyzi = np.column_stack([cloud.x_m, cloud.y_m, cloud.z_m, cloud.intensity])
        pub_ns = cloud.device_ns if cloud.device_ns is not None else cloud.host_utc_ns
        self.recorder.write_json(
            f"/cloud/{sensor}",
            "foxglove.PointCloud",
            fx.point_cloud(cloud.host_utc_ns, sensor, xyzi),
            log_time_ns=cloud.host_utc_ns,
            publish_time_ns=pub_ns,
        )

    def _batch(self, sensor: str, msg: Message) -> None:
        # Decoded messages go out in batches of one type per sensor, column-wise (field ->
        # list of values), closed every _BATCH_NS or _BATCH_MAX messages: a 1 kHz FOG costs
        # one record per 100 ms instead of a thousand per second.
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

    def _batch_frames(self, sensor: str, frames: KvhFrames) -> None:
        # The KVH reads' frames, batched like _batch does per message (whole reads, so a
        # batch may pass _BATCH_MAX by less than one read) into the same record.
        if sensor in self._batches:
            self._flush_batch(sensor)
        batch = self._frame_batches.get(sensor)
        if batch is not None and (
            batch[3] >= _BATCH_MAX or frames.stamp.host_mono_ns - batch[0] >= _BATCH_NS
        ):
            self._flush_frame_batch(sensor)
            batch = None
        if batch is None:
            st = frames.stamp
            self._frame_batches[sensor] = (
                st.host_mono_ns,
                st.host_utc_ns,
                [frames],
                len(frames),
            )
        else:
            batch[2].append(frames)
            self._frame_batches[sensor] = (batch[0], batch[1], batch[2], batch[3] + len(frames))

    def _flush_frame_batch(self, sensor: str) -> None:
        batch = self._frame_batches.pop(sensor, None)
        if batch is None or self.recorder is None:
            return
        _, log_ns, reads, count = batch
        # The text _ENCODE_JSON gives for {"type", "sensor", "count", "fields": columns},
        # with the columns written directly as JSON (kvh_columns_json: same characters).
        text = (
            f'{{"type":"ImuSample","sensor":{_ENCODE_JSON(sensor)},"count":{count},'
            f'"fields":{kvh_columns_json(reads)}}}'
        )
        self.recorder.write(
            f"/sensors/{sensor}",
            "cslam.MessageBatch",
            text.encode(),
            log_time_ns=log_ns,
            publish_time_ns=log_ns,
        )

    def _flush_batch(self, sensor: str) -> None:
        self._flush_frame_batch(sensor)
        batch = self._batches.pop(sensor, None)
        if not batch or self.recorder is None:
            return
        names = _field_names(type(batch[0]))
        columns = {n: [getattr(m, n) for m in batch] for n in names if n != "sensor"}
        obj = {"type": type(batch[0]).__name__, "sensor": sensor, "count": len(batch)}
        first = batch[0]
        log_ns = first.host_utc_ns
        pub_ns = first.device_ns if first.device_ns is not None else log_ns
        data = batch_json(obj, columns)
        self.recorder.write(
            f"/sensors/{sensor}",
            "cslam.MessageBatch",
            data.encode(),
            log_time_ns=log_ns,
            publish_time_ns=pub_ns,
        )

    def _flush_batches(self, now_mono_ns: int, force: bool = False) -> None:
        for sensor, fb in list(self._frame_batches.items()):
            if force or now_mono_ns - fb[0] >= _BATCH_NS:
                self._flush_frame_batch(sensor)
        for sensor, batch in list(self._batches.items()):
            if force or now_mono_ns - batch[0].host_mono_ns >= _BATCH_NS:
                self._flush_batch(sensor)

    def _record_map(self, stamp: Stamp) -> None:
        assert self.recorder is not None
        feats = self.estimator.global_features()
        self.recorder.write_json(
            "/map",
            "foxglove.SceneUpdate",
            fx.scene_update_features(
                stamp.host_utc_ns,
                self._frame,
                f"submap{self.estimator.submap_sequence}",
                [(float(p[0]), float(p[1]), c.tolist()) for _, p, c in feats],
            ),
            log_time_ns=stamp.host_utc_ns,
        )

    def _submap_closed(self, closed: ClosedSubmap, stamp: Stamp) -> None:
        self.stats.submaps_closed += 1
        if self.recorder is not None:
            self.recorder.write_json(
                "/submap/closed", "cslam.Message", closed.as_dict(), log_time_ns=stamp.host_utc_ns
            )
        self._log(stamp, 2, f"sub-map {closed.sequence} closed ({closed.reason})")
        for listener in self.submap_listeners:
            listener(closed)

    def _health_change(self, change: HealthChange, stamp: Stamp) -> None:
        level = {2: 4, 4: 3, 6: 2}.get(change.severity, 2)  # MAV severity -> foxglove level
        self._log(stamp, level, change.text)
        for out in self.outputs:
            out.status(change.severity, change.text, stamp.host_mono_ns)

    def _log(self, stamp: Stamp, level: int, text: str) -> None:
        if self.recorder is not None:
            self.recorder.write_json(
                "/log",
                "foxglove.Log",
                fx.log_message(stamp.host_utc_ns, level, text, self.cfg.display_name),
                log_time_ns=stamp.host_utc_ns,
            )

    def _status(self, stamp: Stamp) -> None:
        if self.recorder is None:
            return
        snap = self.health.snapshot(stamp.host_mono_ns)
        for key, extra in self.health_extras.items():
            snap[key] = extra()
        snap["reorder"] = dataclasses.asdict(self.reorder.stats)
        snap["estimator"] = self.estimator.counters.by_kind
        if self.clocks:
            snap["device_clocks"] = {
                name: {
                    "offset_ns": c.offset_ns,
                    "last_delay_ms": c.stats.last_delay_ns / 1e6,
                    "mapped": c.stats.mapped,
                    "outliers": c.stats.outliers,
                    "resets": c.stats.resets,
                }
                for name, c in self.clocks.items()
            }
        self.recorder.write_json(
            "/health", "cslam.Health", _jsonable(snap), log_time_ns=stamp.host_utc_ns
        )
