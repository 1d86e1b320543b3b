"""The fusion node over the fleet link: ask, collect, fuse, answer (``cslam-hil fusion-node``).

At each fusion round the node sends every boat a close request, collects the sub-maps that
come back (until every boat answered or ``collect_timeout_s`` passed: then it fuses those
that came), fuses them with :class:`~cslam_hil.runtime.fusion_node.FusionNode` and sends
each fused boat its new origin, then (``send_global_map``) every boat it can reach the
global map (:class:`~cslam_hil.link.codec.GlobalMap`, float32, for display). At most one
map is in flight per boat: on a slow radio maps never queue up behind each other, a round
whose map finds the previous one still in flight skips that boat (``global_maps_skipped``;
the next round's map is the fresher one anyway). Origins are single frames and go before
the map's chunks. A node taking over from another's log rebuilds the global map first
(:meth:`FusionNodeService.resume`).

A boat's sub-maps are fused in sequence order, each once (idempotent per (vehicle,
sequence)): one closed by the boat's own policy between two rounds is fused before the one
that answers the request; a duplicate (a boat resending after a lost acknowledgement) is
counted and dropped; a sub-map that comes after its round's timeout is fused at the next
round.

Every received sub-map is recorded (``/link/submap``, the decoded float32 values as
float64, with the round it answers) beside the node's fusion records, so a node taking over
can rebuild the global map from the log; ``/health`` carries the link's counters.

The node goes on when its recording fails (a full disk: the recorder keeps going, see
recording/writer.py): it fuses and answers the boats, says so on its status sink (stderr)
and on ``/log``, and ``/health`` carries the recording's state once a segment is open
again (runtime/recording_watch.py, the boat daemon's wording). Its work is supervised
(cslam_hil/supervision.py, as the daemon's): an exception in the fusion loop, the link's
poller or a datagram's handling is said with the task's name on the status sink and
``/log``, counted in ``/health`` (``task_restarts``), and the work goes on.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cslam_hil.config import LinkProtocolConfig, link_key
from cslam_hil.link.codec import CloseRequest, GlobalMap, OriginUpdate, SubmapMessage
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.udp import UdpLink
from cslam_hil.messages import ClosedSubmap, OriginEvent
from cslam_hil.recording.schemas import log_level, log_message
from cslam_hil.runtime.boat_link import transfer_options
from cslam_hil.runtime.clock import Clock
from cslam_hil.runtime.fusion_node import FusionNode
from cslam_hil.runtime.node_log import SUBMAP_TOPIC, read_node_log
from cslam_hil.runtime.recording_watch import RecordingWatch
from cslam_hil.supervision import Supervisor, failure_text

__all__ = ["FusionNodeService", "NodeStats", "ResumeReport"]

# What a re-fusion must reproduce of the logged summary (all but the timing).
_CHECKED = (
    "vehicles",
    "duplicates_found",
    "features_added",
    "global_features",
    "max_constraint_chi2",
    "trace_reduction",
    "position_trace_before_m2",
    "position_trace_after_m2",
)

_HEALTH_PERIOD_NS = 1_000_000_000


@dataclass
class NodeStats:
    rounds: int = 0
    submaps_received: int = 0
    submaps_duplicate: int = 0
    submaps_fused: int = 0
    late_answers: int = 0
    """Boats that had not answered a round's close request by its timeout."""
    unreachable: int = 0
    """Boats not asked at a round: not heard from yet (no route to them)."""
    joined: int = 0
    """Boats registered from their first sub-map (its own origin)."""
    joined_late: int = 0
    """Of those, boats whose first sub-map heard was not their first (sequence > 0)."""
    origins_sent: int = 0
    global_maps_sent: int = 0
    global_maps_delivered: int = 0
    """Global map transfers the boat acknowledged."""
    global_maps_skipped: int = 0
    """Boats not sent a round's map: their previous one was still in flight."""
    global_maps_failed: int = 0
    """Global map transfers that expired (the next round's map replaces them)."""
    foreign: int = 0
    """Valid messages from systems that are not our boats, or not sub-maps."""
    resumed_fusions: int = 0
    """Fusions redone from the log this node took over from (:meth:`resume`)."""
    resumed_submaps: int = 0
    """Sub-maps of that log (fused again, or pending)."""


@dataclass(frozen=True)
class ResumeReport:
    """What :meth:`FusionNodeService.resume` rebuilt."""

    path: str
    complete: bool
    """The log had its footer (False: a killed node's, read to its last flushed chunk)."""
    error: str | None
    """Why the read of a cut-short log stopped."""
    round: int
    """The last round of the log; the next round is one more."""
    fusions: int
    submaps_fused: int
    submaps_pending: int
    """Sub-maps in the log that no fusion used (fused at the next round)."""
    global_features: int


class FusionNodeService:
    """See the module docstring. ``clock`` stamps fusions and records (the rig's simulated
    clock in the desk rig); ``link_clock`` runs the link's timers and the collection timeout.
    ``vehicles`` (name -> vehicle id, default: the node's) are the boats asked for sub-maps;
    those the node does not know yet join it with their first sub-map's own origin
    (:meth:`FusionNode.add_vehicle`), so a node started after the boats fuses them right.
    ``send_global_map``: after each fusion, send the boats the global map. ``status``
    gets the lines an operator must read (a failed recording, a restarted task), besides
    ``/log``; ``name`` names the node on them."""

    def __init__(
        self,
        node: FusionNode,
        system_id: int,
        link: LinkProtocolConfig,
        clock: Clock,
        link_clock: Clock | None = None,
        collect_timeout_s: float = 5.0,
        vehicles: dict[str, int] | None = None,
        send_global_map: bool = True,
        signing_state: Path | None = None,
        status: Callable[[str], None] | None = None,
        name: str = "fusion-node",
    ) -> None:
        if not collect_timeout_s > 0:
            raise ValueError("collect_timeout_s must be > 0")
        self.node = node
        self.clock = clock
        self.link_clock = link_clock or clock
        self.collect_timeout_s = collect_timeout_s
        self.stats = NodeStats()
        fleet = dict(node.vehicles if vehicles is None else vehicles)
        for name, vid in node.vehicles.items():
            if fleet.get(name) != vid:
                raise ValueError(f"node vehicle {name!r} ({vid}) is not in vehicles")
        self.fleet = fleet
        self.names = {vid: name for name, vid in fleet.items()}
        self.endpoint = LinkEndpoint(
            system_id,
            link.component_id,
            transfer_options(link),
            payload_type=link.payload_type,
            key=link_key(link),
            first_transfer=(self.link_clock.now().host_utc_ns // 1_000_000) & 0xFFFF,
            heartbeat_period_ns=int(1e9 / link.heartbeat_hz),
        )
        self.name = name
        self.status = status
        self.task_restarts: dict[str, int] = {}
        self._closing = False
        self.supervisor = Supervisor(self._task_failed, stopped=lambda: self._closing)
        rec = node.recorder
        self._recording_watch = None if rec is None else RecordingWatch(rec, "fusion goes on")
        lc = self.link_clock
        self.udp = UdpLink(
            self.endpoint,
            link.url,
            self._on_message,
            lc.monotonic_ns,
            lambda: lc.now().host_utc_ns,
            state_path=signing_state,
            on_failure=self._task_failed,
        )
        self.udp.after_io = self._after_io
        self.send_global_map = send_global_map
        self._map_in_flight: dict[int, int] = {}  # vehicle id -> transfer id
        self.round = 0
        self._pending: dict[str, dict[int, ClosedSubmap]] = {n: {} for n in fleet}
        self._next_seq: dict[str, int | None] = dict.fromkeys(fleet)
        self._answered: dict[str, int] = dict.fromkeys(fleet, 0)
        self._arrived = asyncio.Event()
        self._next_health_ns: int | None = None
        self._start_ns: int | None = None

    def resume(self, path: str) -> ResumeReport:
        """Take over from the node log ``path``: re-fuse its sub-maps in the same fusions and
        order as the node that wrote it (the global map and the origins come out bit for
        bit the same; checked against every logged summary), remember which (vehicle,
        sequence) were fused so that resent ones are dropped, queue the unfused ones for the
        next round, and continue the round count. Call on a fresh service (nothing fused),
        before :meth:`start`; the restored sub-maps and re-fusions are recorded again, so
        this node's own log can be taken over in turn. :class:`ValueError` naming the file
        for a bad log, or a re-fusion that differs (other fusion options, another core)."""
        if self.stats.rounds or self.node.events or any(self._pending.values()):
            raise ValueError("resume needs a fresh fusion node service (nothing fused yet)")
        log = read_node_log(path, self.fleet)
        rec = self.node.recorder
        if rec is not None:
            utc = self.clock.now().host_utc_ns
            for name, subs in log.received.items():
                for seq, c in subs.items():
                    rec.write_json(
                        SUBMAP_TOPIC,
                        "cslam.Message",
                        {
                            **c.as_dict(),
                            "round": log.answered[(name, seq)],
                            "host_utc_ns": utc,
                            "restored_from": log.path,
                        },
                        log_time_ns=utc,
                    )
            rec.flush()
        fused: dict[str, set[int]] = {}
        for f in log.fusions:
            for name in self.fleet:  # fleet order, as fuse_pending registers them
                first = f.submaps.get(name)
                if first is not None and name not in self.node.vehicles:
                    self.node.add_vehicle(
                        name,
                        self.fleet[name],
                        np.asarray(first.origin),
                        np.asarray(first.origin_covariance).reshape(3, 3),
                    )
            self.node.fuse(f.submaps, f.t_ns, f.round)
            again = self.node.events[-1]
            for key in _CHECKED:
                if key in f.summary and again[key] != f.summary[key]:
                    raise ValueError(
                        f"{path}: re-fusing the fusion at t_ns {f.t_ns} gives {key} "
                        f"{again[key]}, the log has {f.summary[key]} (other fusion options "
                        "or another core than the node that wrote it?)"
                    )
            for name, c in f.submaps.items():
                fused.setdefault(name, set()).add(c.sequence)
        pending = 0
        for name, subs in log.received.items():
            done = fused.get(name, set())
            if done:
                self._next_seq[name] = max(done) + 1
            for seq, c in subs.items():
                if seq not in done and (not done or seq > max(done)):
                    self._pending[name][seq] = c
                    pending += 1
            self._answered[name] = log.rounds.get(name, 0)
        self.round = log.last_round
        self.stats.resumed_fusions = len(log.fusions)
        self.stats.resumed_submaps = sum(len(s) for s in log.received.values())
        if log.fusions:
            self.node.skip_first_delay()
        return ResumeReport(
            log.path,
            log.complete,
            log.error,
            self.round,
            len(log.fusions),
            sum(len(f.submaps) for f in log.fusions),
            pending,
            self.node.clsf.num_features,
        )

    async def start(self) -> None:
        self._closing = False
        await self.udp.start()

    async def close(self) -> None:
        self._closing = True
        await self.udp.close()

    def health(self) -> dict[str, Any]:
        return {
            **dataclasses.asdict(self.stats),
            **self.endpoint.counters(),
            "udp": dataclasses.asdict(self.udp.stats),
        }

    def _on_message(self, r: Received) -> None:
        m = r.message
        name = self.names.get(r.source_system)
        if name is None or not isinstance(m, SubmapMessage):
            self.stats.foreign += 1
            return
        c = m.submap
        if c.vehicle_id != r.source_system:
            self.stats.foreign += 1
            return
        nxt = self._next_seq[name]
        if (nxt is not None and c.sequence < nxt) or c.sequence in self._pending[name]:
            self.stats.submaps_duplicate += 1
            return
        self.stats.submaps_received += 1
        self._pending[name][c.sequence] = c
        if m.round:
            self._answered[name] = max(self._answered[name], m.round)
        rec = self.node.recorder
        if rec is not None:
            stamp = self.clock.now()
            rec.write_json(
                "/link/submap",
                "cslam.Message",
                {**c.as_dict(), "round": m.round, "host_utc_ns": stamp.host_utc_ns},
                log_time_ns=stamp.host_utc_ns,
            )
            # On file before the link acknowledges it (the ACK leaves after this returns):
            # a boat never drops a sub-map that a node taking over from this log lacks.
            rec.flush()
        self._arrived.set()

    async def fusion_round(self) -> dict[str, OriginUpdate]:
        """One round: close requests out, sub-maps in (or the timeout), fuse, origins out."""
        self.round += 1
        self.stats.rounds += 1
        utc = self.clock.now().host_utc_ns
        # Only boats the link can reach (heard from, when we listen): a request queued for
        # one that is not would arrive, late, rounds after it meant anything.
        asked = [n for n, vid in self.fleet.items() if self.udp.reachable(vid)]
        self.stats.unreachable += len(self.fleet) - len(asked)
        for name in asked:
            self.udp.send(self.fleet[name], CloseRequest(self.round, utc))
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.collect_timeout_s
        while any(self._answered[n] < self.round for n in asked):
            left = deadline - loop.time()
            if left <= 0:
                break
            self._arrived.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._arrived.wait(), timeout=left)
        self.stats.late_answers += sum(self._answered[n] < self.round for n in asked)
        return self.fuse_pending(self.clock.now().host_utc_ns)

    def fuse_pending(self, utc_ns: int) -> dict[str, OriginUpdate]:
        """Fuse every boat's pending sub-maps that are next in its sequence; origins out."""
        runs: dict[str, list[ClosedSubmap]] = {}
        for name, pending in self._pending.items():
            seq = self._next_seq[name]
            if seq is None and pending:
                seq = min(pending)  # the first sub-map this node hears of
            run = []
            while seq is not None and seq in pending:
                run.append(pending.pop(seq))
                seq += 1
            self._next_seq[name] = seq
            if run:
                runs[name] = run
                if name not in self.node.vehicles:
                    c = run[0]
                    self.node.add_vehicle(
                        name,
                        self.fleet[name],
                        np.asarray(c.origin),
                        np.asarray(c.origin_covariance).reshape(3, 3),
                    )
                    self.stats.joined += 1
                    self.stats.joined_late += c.sequence > 0
        replies: dict[str, OriginEvent] = {}
        for i in range(max((len(r) for r in runs.values()), default=0)):
            batch = {n: r[i] for n, r in runs.items() if i < len(r)}
            replies.update(self.node.fuse(batch, utc_ns, self.round))
            self.stats.submaps_fused += len(batch)
        out: dict[str, OriginUpdate] = {}
        for name, event in replies.items():
            vid = self.fleet[name]
            update = OriginUpdate(vid, event.submap, self.round, event.origin, event.covariance)
            self.udp.send(vid, update)
            self.stats.origins_sent += 1
            out[name] = update
        if out and self.send_global_map:
            self._send_global_map(utc_ns)
        return out

    def _send_global_map(self, utc_ns: int) -> None:
        message = GlobalMap.from_features(self.round, utc_ns, self.node.global_features())
        for vid in self.fleet.values():
            if not self.udp.reachable(vid):
                continue
            if vid in self._map_in_flight:
                self.stats.global_maps_skipped += 1
                continue
            self._map_in_flight[vid] = self.udp.send(vid, message)
            self.stats.global_maps_sent += 1

    def _after_io(self) -> None:
        t = self.endpoint.transfers
        for key, counter in ((t.acked, "global_maps_delivered"), (t.failed, "global_maps_failed")):
            for vid, tid in key:
                if self._map_in_flight.get(vid) == tid:
                    del self._map_in_flight[vid]
                    setattr(self.stats, counter, getattr(self.stats, counter) + 1)
        t.acked.clear()
        t.failed.clear()

    def record_health(self, force: bool = False) -> None:
        """``/health`` with the link counters, at most once a second of ``clock`` time
        (unless ``force``)."""
        rec = self.node.recorder
        now = self.clock.now()
        if rec is None:
            return
        if (
            not force
            and self._next_health_ns is not None
            and now.host_mono_ns < self._next_health_ns
        ):
            return
        self._next_health_ns = now.host_mono_ns + _HEALTH_PERIOD_NS
        snap: dict[str, Any] = {"link": self.health()}
        recording = self._recording_watch.health() if self._recording_watch else None
        if recording is not None:
            snap["recording"] = recording
        if self.task_restarts:
            snap["task_restarts"] = dict(self.task_restarts)
        rec.write_json("/health", "cslam.Health", snap, now.host_utc_ns)

    def _say(self, level: int, text: str) -> None:
        """A line for the operator: on the status sink and ``/log`` (foxglove level)."""
        if self.status is not None:
            self.status(text)
        rec = self.node.recorder
        if rec is not None:
            utc = self.clock.now().host_utc_ns
            rec.write_view("/log", "foxglove.Log", log_message(utc, level, text, self.name), utc)

    def _task_failed(self, task: str, exc: Exception) -> None:
        self.task_restarts[task] = self.task_restarts.get(task, 0) + 1
        self._say(4, failure_text(task, exc))

    def check_recording(self) -> None:
        """Say when the recording failed or resumed (in a new segment)."""
        change = self._recording_watch.change() if self._recording_watch else None
        if change is not None:
            severity, text = change
            self._say(log_level(severity), text)

    async def run(self, stop: asyncio.Event, duration_s: float | None = None) -> None:
        """Fuse on the node's schedule (``FusionNode.due``) until ``stop`` or ``duration_s``;
        the loop is supervised (a fault in a round is said, and the schedule goes on)."""
        if self._start_ns is None:
            self._start_ns = self.clock.monotonic_ns()
        end_ns = None if duration_s is None else self._start_ns + int(duration_s * 1e9)
        await self.supervisor.run("fusion", functools.partial(self._loop, stop, end_ns))

    async def _loop(self, stop: asyncio.Event, end_ns: int | None) -> None:
        assert self._start_ns is not None
        while not stop.is_set():
            now = self.clock.monotonic_ns()
            if end_ns is not None and now >= end_ns:
                return
            if self.node.due(now - self._start_ns):
                await self.fusion_round()
            self.record_health()
            if self.node.recorder is not None:
                self.node.recorder.maybe_flush(now)
                self.check_recording()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=0.05)
