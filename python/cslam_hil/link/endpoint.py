"""One system's end of the link, sans-I/O: messages <-> signed TUNNEL frames.

:class:`LinkEndpoint` joins the codec (messages <-> bytes), the transfers (chunks, ACKs,
resends, rate) and the framing (TUNNEL, signing). The caller feeds it received datagrams
and the time, and sends what :meth:`LinkEndpoint.poll` returns; see
:mod:`cslam_hil.link.udp` for the asyncio driver over UDP.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from cslam_hil.link.codec import LinkMessage, decode, encode
from cslam_hil.link.framing import DEFAULT_PAYLOAD_TYPE, Heartbeat, TunnelFraming
from cslam_hil.link.transfer import TransferEndpoint, TransferOptions

__all__ = ["LinkEndpoint", "Received"]


@dataclass(frozen=True, slots=True)
class Received:
    """A complete, valid message from ``source_system``."""

    source_system: int
    message: LinkMessage


class LinkEndpoint:
    """See the module docstring. ``now_ns`` is any monotonic time (timers, rate), ``utc_ns``
    the UTC time (signing timestamps)."""

    def __init__(
        self,
        system_id: int,
        component_id: int,
        options: TransferOptions | None = None,
        *,
        payload_type: int = DEFAULT_PAYLOAD_TYPE,
        key: bytes | None = None,
        first_transfer: int = 0,
        heartbeat_period_ns: int = 1_000_000_000,
    ) -> None:
        if heartbeat_period_ns <= 0:
            raise ValueError("heartbeat_period_ns must be > 0")
        self.system_id = system_id
        self.framing = TunnelFraming(system_id, component_id, payload_type, key)
        self.transfers = TransferEndpoint(options, first_transfer)
        self.malformed = 0
        """Complete messages (CRC-32 good) that failed to decode: counted and dropped."""
        self.peers_seen_ns: dict[int, int] = {}
        """Last time each system was heard (any accepted frame)."""
        self.last_sources: set[int] = set()
        """Systems with an accepted frame in the last received datagram (routing)."""
        self._heartbeat_period_ns = heartbeat_period_ns
        self._next_heartbeat_ns: int | None = None

    def send(self, target_system: int, message: LinkMessage, now_ns: int) -> int:
        """Queue ``message`` for ``target_system``; its transfer id."""
        return self.send_encoded(target_system, encode(message), now_ns)

    def send_encoded(self, target_system: int, encoded: tuple[int, bytes], now_ns: int) -> int:
        """:meth:`send` of a message already encoded (``codec.encode``'s kind and bytes)."""
        kind, data = encoded
        return self.transfers.send(target_system, int(kind), data, now_ns)

    def receive(self, datagram: bytes, now_ns: int, utc_ns: int) -> list[Received]:
        """The messages one received datagram completes (bad frames counted and skipped)."""
        return self._handle(self.framing.unpack(datagram, utc_ns), now_ns)

    def receive_stream(self, data: bytes, now_ns: int, utc_ns: int) -> list[Received]:
        """As :meth:`receive` for bytes of a stream transport (serial)."""
        return self._handle(self.framing.unpack_stream(data, utc_ns), now_ns)

    def _handle(self, frames: list[Any], now_ns: int) -> list[Received]:
        out: list[Received] = []
        self.last_sources = {f.source_system for f in frames}
        for f in frames:
            self.peers_seen_ns[f.source_system] = now_ns
            if isinstance(f, Heartbeat):
                continue
            for d in self.transfers.on_payload(f.source_system, f.payload, now_ns):
                try:
                    out.append(Received(d.source_system, decode(d.kind, d.data)))
                except ValueError:
                    self.malformed += 1
        return out

    def poll(self, now_ns: int, utc_ns: int) -> list[tuple[int, bytes]]:
        """Frames to send now, each with its target system (0 = everyone: heartbeats)."""
        out: list[tuple[int, bytes]] = []
        if self._next_heartbeat_ns is None or now_ns >= self._next_heartbeat_ns:
            self._next_heartbeat_ns = now_ns + self._heartbeat_period_ns
            out.append((0, self.framing.heartbeat(utc_ns)))
        for o in self.transfers.poll(now_ns):
            out.append((o.target_system, self.framing.pack(o.target_system, o.payload, utc_ns)))
        return out

    def counters(self) -> dict[str, Any]:
        """Every counter, for ``/health``."""
        return {
            "transfer": dataclasses.asdict(self.transfers.counters),
            "framing": dataclasses.asdict(self.framing.counters),
            "malformed": self.malformed,
            "in_flight": self.transfers.in_flight,
            "peers": sorted(self.peers_seen_ns),
        }
