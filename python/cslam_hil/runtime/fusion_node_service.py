"""The fusion node over the fleet link: ask, collect, fuse, answer (``cslam-hil fusion-node``).

At each fusion round the node sends every boat a close request, collects the sub-maps that
come back (until every boat answered or ``collect_timeout_s`` passed: then it fuses those
that came), fuses them with :class:`~cslam_hil.runtime.fusion_node.FusionNode` and sends
each fused boat its new origin. A boat's sub-maps are fused in sequence order, each once
(idempotent per (vehicle, sequence)): one closed by the boat's own policy between two
rounds is fused before the one that answers the request; a duplicate (a boat resending
after a lost acknowledgement) is counted and dropped; a sub-map that comes after its
round's timeout is fused at the next round.

Every received sub-map is recorded (``/link/submap``, the decoded float32 values as
float64, with the round it answers) beside the node's fusion records, so a node taking over
can rebuild the global map from the log; ``/health`` carries the link's counters.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from cslam_hil.config import LinkProtocolConfig, link_key
from cslam_hil.link.codec import CloseRequest, OriginUpdate, SubmapMessage
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.udp import UdpLink
from cslam_hil.messages import ClosedSubmap
from cslam_hil.runtime.boat_link import transfer_options
from cslam_hil.runtime.clock import Clock
from cslam_hil.runtime.fusion_node import FusionNode

__all__ = ["FusionNodeService", "NodeStats"]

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
    foreign: int = 0
    """Valid messages from systems that are not our boats, or not sub-maps."""


class FusionNodeService:
    """See the module docstring. ``clock`` stamps fusions and records (the rig's simulated
    clock in the desk rig); ``link_clock`` runs the link's timers and the collection timeout.
    ``vehicles`` (name -> vehicle id, default: the node's) are the boats asked for sub-maps;
    those the node does not know yet join it with their first sub-map's own origin
    (:meth:`FusionNode.add_vehicle`), so a node started after the boats fuses them right."""

    def __init__(
        self,
        node: FusionNode,
        system_id: int,
        link: LinkProtocolConfig,
        clock: Clock,
        link_clock: Clock | None = None,
        collect_timeout_s: float = 5.0,
        vehicles: dict[str, int] | None = None,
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
        lc = self.link_clock
        self.udp = UdpLink(
            self.endpoint, link.url, self._on_message, lc.monotonic_ns, lambda: lc.now().host_utc_ns
        )
        self.round = 0
        self._pending: dict[str, dict[int, ClosedSubmap]] = {n: {} for n in fleet}
        self._next_seq: dict[str, int | None] = dict.fromkeys(fleet)
        self._answered: dict[str, int] = dict.fromkeys(fleet, 0)
        self._arrived = asyncio.Event()
        self._next_health_ns: int | None = None

    async def start(self) -> None:
        await self.udp.start()

    async def close(self) -> None:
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
        replies: dict[str, dict[str, Any]] = {}
        for i in range(max((len(r) for r in runs.values()), default=0)):
            batch = {n: r[i] for n, r in runs.items() if i < len(r)}
            replies.update(self.node.fuse(batch, utc_ns))
            self.stats.submaps_fused += len(batch)
        out: dict[str, OriginUpdate] = {}
        for name, event in replies.items():
            vid = self.fleet[name]
            o = event["origin"]
            update = OriginUpdate(
                vid, event["submap"], self.round, (o[0], o[1], o[2]), tuple(event["covariance"])
            )
            self.udp.send(vid, update)
            self.stats.origins_sent += 1
            out[name] = update
        return out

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
        rec.write_json("/health", "cslam.Health", {"link": self.health()}, now.host_utc_ns)

    async def run(self, stop: asyncio.Event, duration_s: float | None = None) -> None:
        """Fuse on the node's schedule (``FusionNode.due``) until ``stop`` or ``duration_s``."""
        start_ns = self.clock.monotonic_ns()
        end_ns = None if duration_s is None else start_ns + int(duration_s * 1e9)
        while not stop.is_set():
            now = self.clock.monotonic_ns()
            if end_ns is not None and now >= end_ns:
                return
            if self.node.due(now - start_ns):
                await self.fusion_round()
            self.record_health()
            if self.node.recorder is not None:
                self.node.recorder.maybe_flush(now)
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=0.05)
