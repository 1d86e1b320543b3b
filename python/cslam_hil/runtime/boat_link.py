"""A boat daemon's end of the fleet link: closed sub-maps out, close requests and origins in.

Every sub-map the core closes (by its policy or on the fusion node's request) is queued for
the node and sent one at a time, in sequence order (the node fuses a boat's sub-maps in
order: each one's origin is the previous one's end); a transfer that expires is queued
again at the front, so a sub-map is never skipped, only late. Incoming close requests and
origin updates from the node (and only from its system id) become the core's link events,
stamped by the daemon's clock when they arrive: they are recorded on ``/link/in`` with
their sequence numbers, so ``cslam-hil replay`` applies them at the same point of the event
stream. The link's timers (resends, rate budget, heartbeats) run on ``link_clock``, which
is the daemon's own clock on a boat and the wall clock in the desk rig, whose stamps stand
still while the boats and the node talk.

The global map the node sends after each fusion (:class:`~cslam_hil.link.codec.GlobalMap`)
is recorded on ``/map/global`` (``foxglove.SceneUpdate``, each feature with its 2-sigma
ellipse) as a plain record, not a link event: it never enters the filter, so ``cslam-hil
replay`` must not see it as an input (the ``/estimate`` of a replay stays bit-identical,
and a replay has no node to hear it from; the recording keeps what the boat was shown).

The link's counters go into ``/health`` under ``link``. Its tasks are supervised: a fault
in them is the core's :meth:`~cslam_hil.runtime.boat_core.BoatCore.task_failed`, said and
counted as a sensor reader's is, and the link goes on.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cslam_hil.config import BoatConfig, link_key
from cslam_hil.link.codec import CloseRequest, GlobalMap, OriginUpdate, SubmapMessage, encode
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.transfer import TransferOptions
from cslam_hil.link.udp import UdpLink
from cslam_hil.messages import ClosedSubmap, CloseSubmapEvent
from cslam_hil.recording.schemas import scene_update_features
from cslam_hil.runtime.boat_core import BoatCore
from cslam_hil.runtime.clock import Clock

__all__ = [
    "GLOBAL_MAP_TOPIC",
    "BoatLink",
    "BoatLinkStats",
    "signing_state_path",
    "transfer_options",
]

GLOBAL_MAP_TOPIC = "/map/global"


def transfer_options(link: Any) -> TransferOptions:
    """The transfer options of a link config section (boat or node)."""
    return TransferOptions(
        rate_bytes_per_s=link.rate_bytes_per_s,
        burst_bytes=link.burst_bytes,
        ack_timeout_ns=int(link.ack_timeout_s * 1e9),
        max_retries=link.max_retries,
        reassembly_timeout_ns=int(link.reassembly_timeout_s * 1e9),
        max_message_bytes=link.max_message_kib * 1024,
    )


def signing_state_path(link: Any, system_id: int, recording_dir: Path) -> Path | None:
    """Where a link config section keeps its signing timestamps (None: unsigned link)."""
    if not link.key_file:
        return None
    if link.signing_state:
        return Path(link.signing_state)
    return recording_dir / f"link-signing-{system_id}.json"


@dataclass
class BoatLinkStats:
    close_requests: int = 0
    origins_applied: int = 0
    origins_stale: int = 0
    """Origins for a sub-map that is no longer the current one (the core logs and ignores)."""
    submaps_queued: int = 0
    submaps_delivered: int = 0
    submaps_requeued: int = 0
    """Sub-map transfers that expired and were queued again."""
    global_maps_received: int = 0
    global_map_round: int = 0
    """Fusion round of the last global map received (0: none yet)."""
    global_map_features: int = 0
    """Features in the last global map received."""
    foreign: int = 0
    """Valid messages from a system other than the node, or for another vehicle."""


class BoatLink:
    """See the module docstring."""

    def __init__(
        self,
        cfg: BoatConfig,
        core: BoatCore,
        clock: Clock,
        link_clock: Clock,
        recording_dir: Path | None = None,
    ) -> None:
        link = cfg.link
        key = link_key(link)
        self.cfg = cfg
        self.core = core
        self.clock = clock
        self.link_clock = link_clock
        self.stats = BoatLinkStats()
        self.endpoint = LinkEndpoint(
            cfg.vehicle_id,
            link.component_id,
            transfer_options(link),
            payload_type=link.payload_type,
            key=key,
            # Transfer ids from the clock: a restarted daemon does not reuse the ids the
            # node still remembers as completed.
            first_transfer=(link_clock.now().host_utc_ns // 1_000_000) & 0xFFFF,
            heartbeat_period_ns=int(1e9 / link.heartbeat_hz),
        )
        self.udp = UdpLink(
            self.endpoint,
            link.url,
            self._on_message,
            link_clock.monotonic_ns,
            lambda: link_clock.now().host_utc_ns,
            state_path=signing_state_path(
                link, cfg.vehicle_id, recording_dir or Path(cfg.outputs.mcap.directory)
            ),
            on_failure=lambda task, exc: core.task_failed(task, exc, clock.now()),
        )
        self.udp.after_io = self._after_io
        self._node = link.node_system_id
        self._round = 0
        # Sub-maps wait encoded (float32, about a tenth of the closed sub-map's Python
        # floats: 31 kB for 60 features), so hours without the node cost megabytes, not
        # hundreds of them; the queue is not bounded (a skipped sub-map would stall the
        # node's in-order fusion of this boat).
        self._queue: deque[tuple[int, bytes]] = deque()
        self._in_flight: tuple[int, tuple[int, bytes]] | None = None
        core.submap_listeners.append(self._on_closed)
        core.health_extras["link"] = self.health

    async def start(self) -> None:
        await self.udp.start()

    async def close(self) -> None:
        await self.udp.close()

    @property
    def pending(self) -> int:
        """Sub-maps closed and not yet acknowledged by the node."""
        return len(self._queue) + (self._in_flight is not None)

    @property
    def pending_bytes(self) -> int:
        """Their encoded size, bytes (what they hold in memory)."""
        waiting = sum(len(data) for _, data in self._queue)
        return waiting + (len(self._in_flight[1][1]) if self._in_flight is not None else 0)

    def health(self) -> dict[str, Any]:
        return {
            **dataclasses.asdict(self.stats),
            "pending_submaps": self.pending,
            "pending_bytes": self.pending_bytes,
            **self.endpoint.counters(),
            "udp": dataclasses.asdict(self.udp.stats),
        }

    def _on_closed(self, closed: ClosedSubmap) -> None:
        self._queue.append(encode(SubmapMessage(closed, self._round)))
        self.stats.submaps_queued += 1
        self._pump()

    def _pump(self) -> None:
        if self._in_flight is None and self._queue:
            encoded = self._queue.popleft()
            self._in_flight = (self.udp.send_encoded(self._node, encoded), encoded)

    def _after_io(self) -> None:
        t = self.endpoint.transfers
        if self._in_flight is not None:
            key = (self._node, self._in_flight[0])
            if key in t.acked:
                self.stats.submaps_delivered += 1
                self._in_flight = None
            elif key in t.failed:
                self.stats.submaps_requeued += 1
                self._queue.appendleft(self._in_flight[1])
                self._in_flight = None
        t.acked.clear()
        t.failed.clear()
        self._pump()

    def _on_message(self, r: Received) -> None:
        m = r.message
        if r.source_system != self._node:
            self.stats.foreign += 1
            return
        if isinstance(m, CloseRequest):
            self.stats.close_requests += 1
            self._round = m.round  # the sub-map this closes answers the request
            try:
                self.core.on_link(CloseSubmapEvent(m.round), self.clock.now())
            finally:
                self._round = 0
        elif isinstance(m, OriginUpdate):
            if m.vehicle_id != self.cfg.vehicle_id:
                self.stats.foreign += 1
                return
            current = self.core.estimator.submap_sequence == m.submap
            self.core.on_link(m.as_link_event(), self.clock.now())
            if current:
                self.stats.origins_applied += 1
            else:
                self.stats.origins_stale += 1
        elif isinstance(m, GlobalMap):
            self._on_global_map(m)
        else:
            self.stats.foreign += 1  # a sub-map sent to a boat

    def _on_global_map(self, m: GlobalMap) -> None:
        self.stats.global_maps_received += 1
        self.stats.global_map_round = m.round
        self.stats.global_map_features = m.num_features
        rec = self.core.recorder
        if rec is None:
            return
        stamp = self.clock.now()
        scene = scene_update_features(
            m.fusion_utc_ns,
            "enu",
            "global_map",
            m.features(),
            metadata={"round": str(m.round), "fusion_utc_ns": str(m.fusion_utc_ns)},
        )
        rec.mcap.write_view(GLOBAL_MAP_TOPIC, "foxglove.SceneUpdate", scene, stamp.host_utc_ns)
