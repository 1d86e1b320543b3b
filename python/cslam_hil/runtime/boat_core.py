"""The boat's event core: a deterministic state machine fed by stamped events.

Every input of the boat daemon is one of four events, each carrying the host stamps the
runtime clock read when it happened:

- ``on_data(sensor, bytes, stamp)``: a chunk arrived from a sensor's transport;
- ``on_connection(sensor, connected, stamp)``: a transport opened or lost its link;
- ``on_tick(stamp)``: the periodic housekeeping (reorder-buffer release by timeout, health
  timeouts, pose publication at the configured rate, the sub-map policy);
- ``on_link(event, stamp)``: the fleet link (the fusion node) closes the sub-map or sends
  a fused origin (messages/events.py).

Per data event: bytes -> the sensor's source (its decoder, built by runtime/wiring.py) ->
messages stamped with the chunk's arrival -> health -> measurement time (timing.py) -> the
reorder buffer -> released messages -> the estimator -> publication right after absolute
updates (configurable) -> the outputs (MAVLink to the autopilot) and the recorder.

The recorder (recording/boat_recorder.py) hears of every event with the core's sequence
number, and of everything the core decided; ``cslam-hil replay`` feeds the recorded events
in sequence order through a new core, which reproduces every decision and every float.
Nothing here reads a clock except the optional latency measurement, which never feeds
back into the state.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from cslam_drivers.source import SensorSource
from cslam_hil.config import BoatConfig
from cslam_hil.messages import (
    ClosedSubmap,
    CloseSubmapEvent,
    EstimateOut,
    ImuBatch,
    LinkEvent,
    Message,
    PointCloud,
    Stamp,
    link_event_json,
)
from cslam_hil.recording import McapRecorder
from cslam_hil.recording.boat_recorder import BoatRecorder
from cslam_hil.recording.schemas import log_level
from cslam_hil.runtime.estimator import Applied, VehicleEstimator, slice_cloud
from cslam_hil.runtime.health import HealthChange, HealthMonitor, SensorState
from cslam_hil.runtime.recording_watch import RecordingWatch
from cslam_hil.runtime.reorder_buffer import ReorderBuffer, ReorderOptions
from cslam_hil.runtime.timing import LatencyMeter, MeasurementTiming
from cslam_hil.supervision import failure_text

__all__ = ["BoatCore", "CoreStats", "Output"]

_STATUS_PERIOD_NS = 1_000_000_000
# Degrees of freedom of the absolute updates whose NIS the health monitor judges.
_NIS_DOF = {"gps": 2, "heading": 1}


class Output(Protocol):
    """Where estimates and status go besides the recording (MAVLink to the autopilot)."""

    def publish(self, estimate: EstimateOut) -> None: ...

    def status(self, severity: int, text: str, host_mono_ns: int) -> None: ...

    def tick(self, host_mono_ns: int, degraded: bool) -> None: ...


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


class BoatCore:
    """See the module docstring.

    ``sources``: one decoding source per configured sensor (runtime/wiring.py builds them);
    ``recorder``: the MCAP file to record to, or None; ``latency_clock``: host monotonic
    time, to measure arrival -> estimate sent (bench and tests), or None.
    """

    def __init__(
        self,
        cfg: BoatConfig,
        sources: Mapping[str, SensorSource],
        recorder: McapRecorder | None = None,
        outputs: Sequence[Output] = (),
        latency_clock: Callable[[], int] | None = None,
    ) -> None:
        missing = set(cfg.sensors) - set(sources)
        if missing:
            raise ValueError(f"no source for sensors {sorted(missing)}")
        self.cfg = cfg
        self.sources = dict(sources)
        self.recorder: BoatRecorder | None = None
        self._recording_watch: RecordingWatch | None = None
        if recorder is not None:
            self._recording_watch = RecordingWatch(recorder, "navigation goes on")
            m = cfg.outputs.mcap
            self.recorder = BoatRecorder(
                recorder,
                name=cfg.display_name,
                record_decoded=m.record_decoded,
                point_cloud_hz=m.point_cloud_hz,
            )
        self.outputs = list(outputs)
        self.latency = LatencyMeter(latency_clock) if latency_clock is not None else None
        self.timing = MeasurementTiming(cfg.sensors)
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
        self._started = False
        self.task_restarts: dict[str, int] = {}  # the daemon's tasks restarted after a fault

    @property
    def latencies_ns(self) -> dict[str, list[int]]:
        """Arrival -> estimate sent per trigger sensor (empty without a latency clock)."""
        return self.latency.latencies_ns if self.latency is not None else {}

    # --- events ----------------------------------------------------------------------------

    def on_data(self, sensor: str, data: bytes, stamp: Stamp) -> None:
        seq = self._next_seq()
        self._start(stamp)
        rec = self.recorder
        if rec is not None:
            rec.raw(sensor, "data", stamp, seq, data)
        self.health.on_bytes(sensor, len(data), stamp.host_mono_ns)
        source = self.sources[sensor]
        messages = source.decode(data, stamp)
        spacing = self.timing.spacing_ns[sensor]
        self.health.on_decoder_stats(sensor, source.decoder.stats)
        if len(messages) == 1 and isinstance(messages[0], ImuBatch):
            self._on_imu_batch(sensor, messages[0], spacing, stamp)
            return
        if any(isinstance(m, PointCloud) for m in messages):
            # A lidar turn becomes its horizontal slice once, here: the estimator extracts
            # features from it and the recording shows it (the raw packets keep the cloud,
            # and a turn now and then is recorded as a cloud view).
            if rec is not None:
                for m in messages:
                    if isinstance(m, PointCloud):
                        rec.cloud(sensor, m)
            messages = [slice_cloud(m) if isinstance(m, PointCloud) else m for m in messages]
        # The estimate first, the records after: what an autopilot waits for leaves before
        # the (slower) JSON views of the same data are written. Messages keep the decoder's
        # empty ``sensor`` field; the sensor travels beside them (copying frozen messages
        # to set it costs more than all of the filter's input handling).
        self.stats.messages += len(messages)
        self._feed_inputs(sensor, messages, spacing, stamp)
        if rec is not None:
            rec.messages(sensor, messages)

    def _on_imu_batch(self, sensor: str, batch: ImuBatch, spacing: int, stamp: Stamp) -> None:
        # A high-rate IMU's read: delta angles merged into one input standing for the whole
        # read (the rotation integral is kept exactly; the filter sees the read's mean rate
        # instead of each frame's, a few ms of zero-order hold at a FOG's noise level).
        n = len(batch)
        self.stats.messages += n
        if batch.delta and spacing:
            self._feed_inputs(sensor, [batch.merged()] if n else [], spacing * max(n, 1), stamp)
        else:
            self._feed_inputs(sensor, batch.samples(), spacing, stamp)
        if self.recorder is not None:
            self.recorder.imu_batch(sensor, batch)

    def _feed_inputs(
        self, sensor: str, inputs: Sequence[Message], spacing: int, stamp: Stamp
    ) -> None:
        times = self.timing.times(sensor, inputs, spacing)
        reorder, health = self.reorder, self.health
        for msg, t in zip(inputs, times, strict=True):
            health.on_message(sensor, stamp.host_mono_ns)
            dropped = reorder.stats.late_dropped
            for late in reorder.push(sensor, t, msg.host_mono_ns, msg):
                self.stats.late_clamped += 1
                self._apply(late.sensor, late.time_ns, late.item, stamp)
            if reorder.stats.late_dropped != dropped:
                health.on_late_dropped(sensor)
        self.stats.late_dropped = reorder.stats.late_dropped
        for r in reorder.pop_ready(stamp.host_mono_ns):
            self._apply(r.sensor, r.time_ns, r.item, stamp)

    def on_connection(self, sensor: str, connected: bool, stamp: Stamp) -> None:
        seq = self._next_seq()
        self._start(stamp)
        if self.recorder is not None:
            self.recorder.raw(sensor, "open" if connected else "close", stamp, seq)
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
        rec = self.recorder
        if self._next_status_ns is None or now >= self._next_status_ns:
            self._next_status_ns = now + _STATUS_PERIOD_NS
            did = True
            if rec is not None:
                rec.health(self.status(stamp), stamp)
                if self.estimator.anchored:
                    self._record_map(rec, stamp)
        for out in self.outputs:
            out.tick(now, self.health.degraded)
        if rec is not None:
            if did:
                self.stats.ticks_recorded += 1
                rec.tick(stamp, seq)
            rec.after_tick(now)
            self._check_recording(stamp)
        return did

    def on_link(self, event: LinkEvent, stamp: Stamp) -> ClosedSubmap | None:
        """A message from the fleet link (the fusion node), applied at once and recorded on
        ``/link/in`` with its sequence number, so a replay applies it at the same point of
        the event stream (or leaves all of them out: the same data as a single boat).

        :class:`CloseSubmapEvent`: close the current sub-map now; the closed sub-map is
        returned (and recorded on ``/submap/closed``). :class:`OriginEvent`: the fused
        estimate of the sub-map's origin replaces the boat's own; ignored (and logged)
        when that sub-map is no longer the current one.
        """
        seq = self._next_seq()
        self._start(stamp)
        if self.recorder is not None:
            self.recorder.link(link_event_json(event), stamp, seq)
        est = self.estimator
        if isinstance(event, CloseSubmapEvent):
            if not est.anchored:
                self._log(stamp, 4, "link: sub-map close asked before the first sub-map")
                return None
            t = est.time_ns
            assert t is not None
            closed = est.close_submap(t, "fusion")
            self._submap_closed(closed, stamp)
            return closed
        if event.submap != est.submap_sequence or not est.anchored:
            self._log(stamp, 4, f"link: origin for sub-map {event.submap} ignored")
            return None
        origin = np.asarray(event.origin, dtype=np.float64).reshape(3)
        cov = np.asarray(event.covariance, dtype=np.float64).reshape(3, 3)
        est.set_origin(origin, cov)
        return None

    def finish(self, stamp: Stamp) -> None:
        """End of input: release what the buffer holds and publish a last estimate.

        Recorded as a tick marked ``final`` so that a replay ends the same way.
        """
        seq = self._next_seq()
        if self.recorder is not None:
            self.recorder.tick(stamp, seq, final=True)
        for r in self.reorder.flush():
            self._apply(r.sensor, r.time_ns, r.item, stamp)
        if self.estimator.anchored:
            self._publish(stamp, "", None)
        if self.recorder is not None:
            self.recorder.finish()

    def status(self, stamp: Stamp) -> dict[str, Any]:
        """What ``/health`` records: the sensors, the reorder buffer, the estimator's
        outcome counters, the device clocks and the extras (the fleet link)."""
        snap = self.health.snapshot(stamp.host_mono_ns)
        for key, extra in self.health_extras.items():
            snap[key] = extra()
        recording = self._recording_watch.health() if self._recording_watch else None
        if recording is not None:
            snap["recording"] = recording
        if self.task_restarts:
            snap["task_restarts"] = dict(self.task_restarts)
        snap["reorder"] = dataclasses.asdict(self.reorder.stats)
        snap["estimator"] = self.estimator.counters.by_kind
        clocks = self.timing.status()
        if clocks:
            snap["device_clocks"] = clocks
        return snap

    def task_failed(self, task: str, exc: BaseException, stamp: Stamp) -> None:
        """A daemon task (a sensor's reader, the tick) raised and is being restarted: said
        on every output (STATUSTEXT, stderr), on ``/log`` and counted in ``/health``."""
        self.task_restarts[task] = self.task_restarts.get(task, 0) + 1
        text = failure_text(task, exc)
        self._log(stamp, 4, text)
        for out in self.outputs:
            out.status(3, text, stamp.host_mono_ns)

    # --- internals -------------------------------------------------------------------------

    def _check_recording(self, stamp: Stamp) -> None:
        """Say when the recording fails (a full disk) and when it goes on in a new segment;
        navigation and the autopilot's messages do not wait for it."""
        change = self._recording_watch.change() if self._recording_watch else None
        if change is None:
            return
        severity, text = change
        self._log(stamp, log_level(severity), text)
        for out in self.outputs:
            out.status(severity, text, stamp.host_mono_ns)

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
        if applied.kind in _NIS_DOF:
            self.health.on_nis(t_ns, applied.nis, _NIS_DOF[applied.kind], applied.accepted > 0)
        self.stats.applied[applied.kind] = self.stats.applied.get(applied.kind, 0) + 1
        if applied.absolute and self.cfg.outputs.publish_on_update and self.estimator.anchored:
            self._publish(stamp, sensor, msg.host_mono_ns)

    def _publish(self, stamp: Stamp, trigger: str, trigger_mono_ns: int | None) -> None:
        e = self.estimator
        pose, cov = e.global_pose()
        t = e.time_ns
        ekf = e.ekf
        assert t is not None
        assert ekf is not None
        # tolist() gives the same Python floats as float() per element, in one call.
        px, py, pyaw = pose.tolist()
        est = EstimateOut(
            time_ns=t,
            host_mono_ns=stamp.host_mono_ns,
            host_utc_ns=stamp.host_utc_ns,
            pose=(px, py, pyaw),
            covariance=tuple(cov.reshape(-1).tolist()),
            velocity_body_mps=e.velocity_body_mps,
            yaw_rate_radps=e.yaw_rate_radps,
            degraded=self.health.degraded,
            submap=e.submap_sequence,
            trigger_sensor=trigger,
            trigger_mono_ns=trigger_mono_ns,
            pose_local=tuple(ekf.pose.tolist()),
            covariance_local=tuple(ekf.pose_covariance.reshape(-1).tolist()),
            origin=tuple(np.asarray(e.origin, dtype=np.float64).tolist()),
            num_features=ekf.num_features,
        )
        self.stats.publishes += 1
        for out in self.outputs:
            out.publish(est)
        if self.latency is not None and trigger_mono_ns is not None:
            self.latency.sent(trigger, trigger_mono_ns)
        if self.recorder is not None:
            self.recorder.estimate(est)

    def _record_map(self, rec: BoatRecorder, stamp: Stamp) -> None:
        feats = self.estimator.global_features()
        rec.feature_map(
            stamp,
            self.estimator.submap_sequence,
            [(float(p[0]), float(p[1]), c.tolist()) for _, p, c in feats],
        )

    def _submap_closed(self, closed: ClosedSubmap, stamp: Stamp) -> None:
        self.stats.submaps_closed += 1
        if self.recorder is not None:
            self.recorder.submap_closed(closed, stamp)
        self._log(stamp, 2, f"sub-map {closed.sequence} closed ({closed.reason})")
        for listener in self.submap_listeners:
            listener(closed)

    def _health_change(self, change: HealthChange, stamp: Stamp) -> None:
        level = log_level(change.severity)
        self._log(stamp, level, change.text)
        for out in self.outputs:
            out.status(change.severity, change.text, stamp.host_mono_ns)

    def _log(self, stamp: Stamp, level: int, text: str) -> None:
        if self.recorder is not None:
            self.recorder.log(stamp, level, text)
