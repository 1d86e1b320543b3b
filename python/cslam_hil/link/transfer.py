"""Messages in TUNNEL-sized chunks: selective-repeat transfers under a byte-rate budget.

Sans-I/O: :class:`TransferEndpoint` is fed received payloads with the time (``now_ns``,
any monotonic scale) and returns what to send; it reads no clock and opens no socket.

Every payload (at most :data:`MAX_PAYLOAD` bytes, a TUNNEL message's) starts with a
13-byte header, little-endian::

    u8 version  u8 kind|flags  u16 transfer  u16 index  u16 count  u32 crc32  u8 pass

``kind`` is the message kind (:class:`~cslam_hil.link.codec.Kind`) or :data:`ACK_KIND`;
flag 0x80 asks the receiver for an acknowledgement (the last chunk of every send pass).
``crc32`` is the CRC-32 (zlib) of the whole message, ``count`` its number of chunks, so
``(source system, transfer, count, crc32)`` names one transfer even when ids wrap. ``pass``
counts the sender's send passes (0 first, then one per resend) so that a late
acknowledgement of an old pass does not trigger a second resend of the same chunks.

An acknowledgement carries the acknowledged transfer's ``transfer``, ``count``, ``crc32``
and ``pass`` in its header and, after it, ``u16 next_missing`` (every chunk below it was
received) and a bitmap of the chunks from ``next_missing + 1`` on (bit ``i`` of byte
``i // 8`` = chunk ``next_missing + 1 + i``). Flag 0x40 on an acknowledgement (``RESET``)
says the receiver dropped what it had (the reassembled message failed its CRC-32).

The receiver acknowledges a completed transfer at once and a flagged chunk of an incomplete
one (the state after a pass). The sender resends the missing chunks when such an
acknowledgement comes in, or, when none comes within ``ack_timeout_ns`` of its last chunk,
resends the missing chunks again (or, before any acknowledgement, probes with the last
chunk, flagged, to learn which are missing); after ``max_retries`` passes the
transfer expires (:attr:`TransferEndpoint.failed`). A completed transfer is remembered
(:attr:`TransferOptions.completed_memory` of them) so that its chunks arriving again
(the sender did not get the acknowledgement) are acknowledged and not delivered twice.

Frames leave under a token bucket of ``rate_bytes_per_s`` with ``burst_bytes`` capacity,
counting each frame's size on the wire (:attr:`TransferOptions.frame_overhead_bytes` plus
the payload): the budget of a SiK-class radio (57-64 kbit/s) is shared with everything
else on it. Acknowledgements and single-chunk messages (close requests, origins) go before
the chunks of long transfers.
"""

from __future__ import annotations

import struct
import zlib
from collections import OrderedDict, deque
from dataclasses import dataclass, field

__all__ = [
    "ACK_KIND",
    "HEADER",
    "MAX_PAYLOAD",
    "Delivered",
    "Outgoing",
    "TransferCounters",
    "TransferEndpoint",
    "TransferOptions",
    "chunk_message",
]

VERSION = 1
MAX_PAYLOAD = 128  # TUNNEL.payload
HEADER = struct.Struct("<BBHHHIB")
ACK_KIND = 0x10
FLAG_ACK_REQUEST = 0x80
FLAG_RESET = 0x40
_KIND_MASK = 0x3F
_ACK_HEAD = struct.Struct("<H")
_MAX_CHUNKS = 0xFFFF


@dataclass(frozen=True)
class TransferOptions:
    """How transfers are chunked, paced and retried."""

    chunk_data_bytes: int = MAX_PAYLOAD - HEADER.size
    """Message bytes per chunk (at most 128 - 13 = 115, the TUNNEL payload less our header)."""
    rate_bytes_per_s: float = 4000.0
    """Byte budget on the wire, bytes per second (a SiK radio at 64 kbit/s carries ~6 KB/s
    of payload at best; leave room for the autopilot's telemetry)."""
    burst_bytes: int = 640
    """Token bucket capacity, bytes (at least one frame: the burst a sender may emit at once)."""
    frame_overhead_bytes: int = 30
    """Wire bytes per frame besides our payload: MAVLink 2 header 10 + CRC 2 + signature 13
    + the TUNNEL fields before the payload 5."""
    ack_timeout_ns: int = 1_000_000_000
    """Without an acknowledgement this long after a pass's last chunk, probe (resend one)."""
    max_retries: int = 20
    """Passes after the first one before a transfer expires (resends and probes)."""
    reassembly_timeout_ns: int = 30_000_000_000
    """An incomplete incoming transfer with no new chunk this long is dropped (expired)."""
    completed_memory: int = 256
    """Completed incoming transfers remembered, to acknowledge their late duplicates."""
    max_message_bytes: int = 256 * 1024
    """Largest incoming message: a transfer that would be longer is refused at its first
    chunk (``oversized``), before any of it is kept (a sub-map of ``n`` states is about
    ``2 n^2`` bytes: 256 KiB holds some 175 features)."""
    max_inbound_per_source: int = 4
    """Incoming transfers reassembled at once per source system; a new one beyond this
    drops that source's least recently heard one (``incoming_expired``)."""

    def validate(self) -> None:
        if not 1 <= self.chunk_data_bytes <= MAX_PAYLOAD - HEADER.size:
            raise ValueError(f"chunk_data_bytes must be in 1..{MAX_PAYLOAD - HEADER.size}")
        if not self.rate_bytes_per_s > 0:
            raise ValueError("rate_bytes_per_s must be > 0")
        if self.burst_bytes < MAX_PAYLOAD + self.frame_overhead_bytes:
            raise ValueError(
                f"burst_bytes must hold one frame ({MAX_PAYLOAD + self.frame_overhead_bytes} B)"
            )
        if self.frame_overhead_bytes < 0:
            raise ValueError("frame_overhead_bytes must be >= 0")
        if self.ack_timeout_ns <= 0 or self.reassembly_timeout_ns <= 0:
            raise ValueError("ack_timeout_ns and reassembly_timeout_ns must be > 0")
        if self.max_retries < 0:
            raise ValueError("max_retries must be >= 0")
        if self.completed_memory < 1:
            raise ValueError("completed_memory must be >= 1")
        if self.max_message_bytes < 1:
            raise ValueError("max_message_bytes must be >= 1")
        if self.max_inbound_per_source < 1:
            raise ValueError("max_inbound_per_source must be >= 1")


@dataclass
class TransferCounters:
    """What the endpoint did; every frame it saw is counted in one of the receive counters."""

    transfers_sent: int = 0
    """Messages handed to :meth:`TransferEndpoint.send`."""
    transfers_acked: int = 0
    """Outgoing transfers the receiver confirmed complete."""
    transfers_expired: int = 0
    """Outgoing transfers given up after max_retries passes."""
    chunks_sent: int = 0
    """Data chunks sent, first passes and resends."""
    chunks_resent: int = 0
    """Of those, resends."""
    acks_sent: int = 0
    bytes_sent: int = 0
    """Wire bytes charged to the budget (payloads + frame overhead)."""
    chunks_received: int = 0
    """Data chunks accepted into a reassembly (new ones)."""
    duplicates: int = 0
    """Data chunks received again (resends, network duplicates, completed transfers)."""
    corrupt: int = 0
    """Payloads with a bad header, or messages failing their CRC-32."""
    acks_received: int = 0
    stale_acks: int = 0
    """Acknowledgements for no transfer in flight (late, duplicated, or of expired ones)."""
    messages_delivered: int = 0
    incoming_expired: int = 0
    """Incoming transfers dropped incomplete after reassembly_timeout_ns (or for a newer
    one of the same source beyond max_inbound_per_source)."""
    oversized: int = 0
    """Chunks of incoming transfers longer than max_message_bytes (refused, not kept)."""


@dataclass(frozen=True, slots=True)
class Outgoing:
    """A payload to send in a TUNNEL to ``target_system``."""

    target_system: int
    payload: bytes


@dataclass(frozen=True, slots=True)
class Delivered:
    """A complete message received from ``source_system``."""

    source_system: int
    kind: int
    data: bytes


def chunk_message(
    kind: int, transfer: int, data: bytes, chunk_bytes: int, pass_: int = 0
) -> list[bytes]:
    """The chunk payloads of a message (the last one flagged for an acknowledgement)."""
    count = max(1, -(-len(data) // chunk_bytes))
    if count > _MAX_CHUNKS:
        raise ValueError(f"message of {len(data)} bytes needs more than {_MAX_CHUNKS} chunks")
    crc = zlib.crc32(data)
    return [
        HEADER.pack(
            VERSION,
            kind | (FLAG_ACK_REQUEST if i == count - 1 else 0),
            transfer,
            i,
            count,
            crc,
            pass_,
        )
        + data[i * chunk_bytes : (i + 1) * chunk_bytes]
        for i in range(count)
    ]


@dataclass
class _Outbound:
    target: int
    kind: int
    transfer: int
    chunks: list[bytes]  # payloads without the ack flag / pass (rebuilt per send)
    crc: int
    acked: set[int] = field(default_factory=set)
    to_send: deque[int] = field(default_factory=deque)
    passes: int = 0
    last_sent_ns: int | None = None
    heard: bool = False  # an acknowledgement came: the missing chunks are known

    @property
    def count(self) -> int:
        return len(self.chunks)


@dataclass
class _Inbound:
    kind: int
    count: int
    crc: int
    chunks: dict[int, bytes] = field(default_factory=dict)
    last_ns: int = 0


_InKey = tuple[int, int, int, int]  # source system, transfer, count, crc32


class TransferEndpoint:
    """One system's sending and receiving side of the link (see the module docstring)."""

    def __init__(self, options: TransferOptions | None = None, first_transfer: int = 0) -> None:
        self.options = options or TransferOptions()
        self.options.validate()
        self.counters = TransferCounters()
        self._next_transfer = first_transfer & 0xFFFF
        self._out: OrderedDict[tuple[int, int], _Outbound] = OrderedDict()
        self._in: dict[_InKey, _Inbound] = {}
        self._completed: OrderedDict[_InKey, None] = OrderedDict()
        self._acks: deque[Outgoing] = deque()
        self._tokens = float(self.options.burst_bytes)
        self._tokens_ns: int | None = None
        self.acked: list[tuple[int, int]] = []
        """(target, transfer) of outgoing transfers confirmed since the caller last cleared it."""
        self.failed: list[tuple[int, int]] = []
        """(target, transfer) of outgoing transfers that expired since last cleared."""

    # --- sending ---------------------------------------------------------------------------

    def send(self, target_system: int, kind: int, data: bytes, now_ns: int) -> int:
        """Queue ``data`` (one message of ``kind``) for ``target_system``; its transfer id."""
        if not 1 <= kind <= _KIND_MASK or kind == ACK_KIND:
            raise ValueError(f"message kind must be in 1..{_KIND_MASK} and not {ACK_KIND}")
        transfer = self._next_transfer
        self._next_transfer = (transfer + 1) & 0xFFFF
        chunks = chunk_message(kind, transfer, data, self.options.chunk_data_bytes)
        out = _Outbound(target_system, kind, transfer, chunks, zlib.crc32(data))
        out.to_send.extend(range(out.count))
        self._out[(target_system, transfer)] = out
        self.counters.transfers_sent += 1
        return transfer

    @property
    def in_flight(self) -> int:
        """Outgoing transfers not yet acknowledged or expired."""
        return len(self._out)

    def poll(self, now_ns: int) -> list[Outgoing]:
        """What to send now: acknowledgements first, then chunks, within the budget; also
        runs the resend and expiry timers."""
        o = self.options
        if self._tokens_ns is not None:
            gained = o.rate_bytes_per_s * (now_ns - self._tokens_ns) / 1e9
            self._tokens = min(float(o.burst_bytes), self._tokens + max(gained, 0.0))
        self._tokens_ns = now_ns
        self._expire_inbound(now_ns)
        out: list[Outgoing] = []
        while self._acks and self._spend(len(self._acks[0].payload)):
            out.append(self._acks.popleft())
            self.counters.acks_sent += 1
        # Short messages (control) before long transfers, each in the order queued.
        order = sorted(self._out.values(), key=lambda t: t.count > 1)
        for t in order:
            if not t.to_send and t.last_sent_ns is not None:
                if now_ns - t.last_sent_ns < o.ack_timeout_ns:
                    continue
                # Timed out: resend what is known to be missing, or, with no
                # acknowledgement yet, probe with one chunk to learn it.
                if not self._new_pass(t, probe=not t.heard):
                    continue
            while t.to_send:
                i = t.to_send[0]
                payload = self._payload(t, i, last=len(t.to_send) == 1)
                if not self._spend(len(payload)):
                    return out
                t.to_send.popleft()
                t.last_sent_ns = now_ns
                self.counters.chunks_sent += 1
                if t.passes:
                    self.counters.chunks_resent += 1
                out.append(Outgoing(t.target, payload))
        return out

    def _spend(self, payload_len: int) -> bool:
        cost = payload_len + self.options.frame_overhead_bytes
        if self._tokens < cost:
            return False
        self._tokens -= cost
        self.counters.bytes_sent += cost
        return True

    def _payload(self, t: _Outbound, i: int, last: bool) -> bytes:
        chunk = t.chunks[i]
        flags = FLAG_ACK_REQUEST if last else 0
        return (
            bytes((chunk[0], t.kind | flags)) + chunk[2:12] + bytes((t.passes & 0xFF,)) + chunk[13:]
        )

    def _new_pass(self, t: _Outbound, probe: bool) -> bool:
        """Start a resend pass of ``t`` (all missing chunks, or one as a probe); False when
        the transfer has expired instead."""
        if t.passes >= self.options.max_retries:
            del self._out[(t.target, t.transfer)]
            self.counters.transfers_expired += 1
            self.failed.append((t.target, t.transfer))
            return False
        t.passes += 1
        missing = [i for i in range(t.count) if i not in t.acked]
        t.to_send = deque(missing[-1:] if probe else missing)
        return True

    def _on_ack(self, source: int, head: tuple[int, ...], body: bytes) -> None:
        _, kind_flags, transfer, _, count, crc, pass_ = head
        t = self._out.get((source, transfer))
        if t is None or t.count != count or t.crc != crc:
            self.counters.stale_acks += 1
            return
        self.counters.acks_received += 1
        t.heard = True
        if kind_flags & FLAG_RESET:
            t.acked.clear()
        else:
            if len(body) < _ACK_HEAD.size:
                self.counters.corrupt += 1
                return
            (next_missing,) = _ACK_HEAD.unpack_from(body)
            got = set(range(min(next_missing, count)))
            bitmap = body[_ACK_HEAD.size :]
            for k, byte in enumerate(bitmap):
                for b in range(8):
                    if byte >> b & 1:
                        i = next_missing + 1 + 8 * k + b
                        if i < count:
                            got.add(i)
            t.acked |= got
        if len(t.acked) == t.count:
            del self._out[(source, transfer)]
            self.counters.transfers_acked += 1
            self.acked.append((source, transfer))
            return
        # The receiver's state after the pass it answers: resend what it misses, once per
        # pass (a late acknowledgement of an older pass changes nothing).
        if pass_ == (t.passes & 0xFF) and not t.to_send:
            self._new_pass(t, probe=False)
        else:
            t.to_send = deque(i for i in t.to_send if i not in t.acked)

    # --- receiving -------------------------------------------------------------------------

    def on_payload(self, source_system: int, payload: bytes, now_ns: int) -> list[Delivered]:
        """A TUNNEL payload from ``source_system``; the messages it completes (0 or 1)."""
        if len(payload) < HEADER.size or len(payload) > MAX_PAYLOAD:
            self.counters.corrupt += 1
            return []
        head = HEADER.unpack_from(payload)
        version, kind_flags, transfer, index, count, crc, pass_ = head
        kind = kind_flags & _KIND_MASK
        if version != VERSION or count == 0 or (kind != ACK_KIND and index >= count):
            self.counters.corrupt += 1
            return []
        if kind == ACK_KIND:
            self._on_ack(source_system, head, payload[HEADER.size :])
            return []
        key = (source_system, transfer, count, crc)
        ask = bool(kind_flags & FLAG_ACK_REQUEST)
        if key in self._completed:
            self.counters.duplicates += 1
            if ask:
                self._queue_ack(key, pass_, count)
            return []
        data = payload[HEADER.size :]
        t = self._in.get(key)
        # The sender's chunk size is that of every chunk but the last: a lower bound of the
        # message's length from any other chunk (a last chunk alone is short and kept).
        shortest = (count - 1) * len(data) + 1 if index < count - 1 else count - 1 + len(data)
        if shortest > self.options.max_message_bytes:
            self.counters.oversized += 1
            if t is not None:
                del self._in[key]
            return []
        if t is None:
            self._limit_inbound(source_system)
            t = self._in[key] = _Inbound(kind, count, crc)
        elif t.kind != kind:
            self.counters.corrupt += 1
            return []
        t.last_ns = now_ns
        if index in t.chunks:
            self.counters.duplicates += 1
        else:
            t.chunks[index] = data
            self.counters.chunks_received += 1
        if len(t.chunks) < count:
            if ask:
                self._queue_ack(key, pass_, self._next_missing(t))
            return []
        del self._in[key]
        message = b"".join(t.chunks[i] for i in range(count))
        if len(message) > self.options.max_message_bytes:
            self.counters.oversized += 1  # chunks of uneven sizes: refused when complete
            return []
        if zlib.crc32(message) != crc:
            self.counters.corrupt += 1
            self._acks.append(
                Outgoing(
                    source_system,
                    HEADER.pack(VERSION, ACK_KIND | FLAG_RESET, transfer, 0, count, crc, pass_),
                )
            )
            return []
        self._completed[key] = None
        while len(self._completed) > self.options.completed_memory:
            self._completed.popitem(last=False)
        self._queue_ack(key, pass_, count)
        self.counters.messages_delivered += 1
        return [Delivered(source_system, kind, message)]

    def _limit_inbound(self, source: int) -> None:
        mine = [(t.last_ns, k) for k, t in self._in.items() if k[0] == source]
        if len(mine) >= self.options.max_inbound_per_source:
            del self._in[min(mine)[1]]
            self.counters.incoming_expired += 1

    @staticmethod
    def _next_missing(t: _Inbound) -> int:
        i = 0
        while i in t.chunks:
            i += 1
        return i

    def _queue_ack(self, key: _InKey, pass_: int, next_missing: int) -> None:
        source, transfer, count, crc = key
        bitmap = b""
        t = self._in.get(key)
        if t is not None and next_missing < count:
            room = 8 * (MAX_PAYLOAD - HEADER.size - _ACK_HEAD.size)
            bits = bytearray((min(count - next_missing - 1, room) + 7) // 8)
            for i in t.chunks:
                k = i - next_missing - 1
                if 0 <= k < 8 * len(bits):
                    bits[k // 8] |= 1 << (k % 8)
            bitmap = bytes(bits)
        head = HEADER.pack(VERSION, ACK_KIND, transfer, 0, count, crc, pass_)
        ack = Outgoing(source, head + _ACK_HEAD.pack(next_missing) + bitmap)
        # One pending acknowledgement per transfer: the newest state replaces an older one.
        self._acks = deque(
            a
            for a in self._acks
            if not (a.target_system == source and a.payload[2:12] == head[2:12])
        )
        self._acks.append(ack)

    def _expire_inbound(self, now_ns: int) -> None:
        limit = self.options.reassembly_timeout_ns
        for key in [k for k, t in self._in.items() if now_ns - t.last_ns >= limit]:
            del self._in[key]
            self.counters.incoming_expired += 1
