"""Chunked transfers, sans-I/O: chunk layout, selective ACK, resends, rate budget, expiry."""

from __future__ import annotations

import random
import struct
import zlib

import pytest

from cslam_hil.link.transfer import (
    ACK_KIND,
    HEADER,
    MAX_PAYLOAD,
    Outgoing,
    TransferEndpoint,
    TransferOptions,
    chunk_message,
)

MS = 1_000_000
FAST = TransferOptions(rate_bytes_per_s=1e9, burst_bytes=1_000_000, ack_timeout_ns=100 * MS)


def test_chunk_layout() -> None:
    data = bytes(range(256)) * 2  # 512 bytes: 4 chunks of 115 + 52
    chunks = chunk_message(1, 0xBEEF, data, 115)
    assert [len(c) for c in chunks] == [128, 128, 128, 128, 13 + 52]
    crc = zlib.crc32(data)
    for i, c in enumerate(chunks):
        flags = 0x80 if i == 4 else 0
        assert struct.unpack_from("<BBHHHIB", c) == (1, 1 | flags, 0xBEEF, i, 5, crc, 0)
    assert b"".join(c[13:] for c in chunks) == data
    assert len(chunk_message(2, 0, b"", 115)) == 1  # an empty message is one chunk


class Channel:
    """A lossy, duplicating, reordering channel between two endpoints, in sim time."""

    def __init__(self, seed: int, drop: float, dup: float, reorder: float) -> None:
        self.rng = random.Random(seed)
        self.drop, self.dup, self.reorder = drop, dup, reorder
        self.in_transit: list[tuple[int, int, Outgoing]] = []  # (arrival, to, payload)

    def put(self, now: int, to: int, frames: list[Outgoing]) -> None:
        for f in frames:
            if self.rng.random() < self.drop:
                continue
            delay = 5 * MS + (
                self.rng.randrange(50 * MS) if self.rng.random() < self.reorder else 0
            )
            self.in_transit.append((now + delay, to, f))
            if self.rng.random() < self.dup:
                self.in_transit.append((now + delay + 3 * MS, to, f))

    def due(self, now: int) -> list[tuple[int, Outgoing]]:
        ready = [(to, f) for t, to, f in self.in_transit if t <= now]
        self.in_transit = [x for x in self.in_transit if x[0] > now]
        return ready


def _run(a: TransferEndpoint, b: TransferEndpoint, channel: Channel, steps: int) -> list[bytes]:
    """Endpoints a (system 1) and b (system 2) over ``channel`` for ``steps`` ms."""
    got = []
    for k in range(steps):
        now = k * MS
        channel.put(now, 2, a.poll(now))
        channel.put(now, 1, b.poll(now))
        for to, f in channel.due(now):
            if to == 2:
                got += [d.data for d in b.on_payload(1, f.payload, now)]
            else:
                a.on_payload(2, f.payload, now)
        if not a.in_flight and not channel.in_transit and k > 10:
            break
    return got


def test_messages_arrive_once_and_exact_through_loss_duplicates_and_reordering() -> None:
    rng = random.Random(5)
    messages = [rng.randbytes(n) for n in (0, 1, 115, 116, 5_000, 40_000, 120_000)]
    a, b = TransferEndpoint(FAST), TransferEndpoint(FAST)
    for m in messages:
        a.send(2, 1, m, 0)
    got = _run(a, b, Channel(seed=1, drop=0.2, dup=0.1, reorder=0.3), 60_000)
    assert sorted(got) == sorted(messages)  # each once, bit-exact
    ca, cb = a.counters, b.counters
    assert ca.transfers_acked == len(messages)
    assert ca.transfers_expired == 0
    assert ca.chunks_resent > 0
    assert cb.duplicates > 0
    # Every chunk that reached b is new or a counted duplicate.
    total_chunks = sum(max(1, -(-len(m) // 115)) for m in messages)
    assert cb.chunks_received == total_chunks
    assert cb.messages_delivered == len(messages)
    # A 120 kB message is more chunks (1044) than one ACK's bitmap covers (904 bits): the
    # cumulative "next missing" slides the window.
    assert 8 * (MAX_PAYLOAD - HEADER.size - 2) < -(-120_000 // 115)


def test_rate_budget_paces_the_wire() -> None:
    opts = TransferOptions(rate_bytes_per_s=4000.0, burst_bytes=640)
    a = TransferEndpoint(opts)
    a.send(2, 1, bytes(20_000), 0)
    sent_by: dict[int, int] = {}
    total = 0
    for k in range(0, 10_000, 10):  # 10 s in 10 ms polls, nobody acknowledging
        for f in a.poll(k * MS):
            total += len(f.payload) + opts.frame_overhead_bytes
        sent_by[k] = total
    for k, total in sent_by.items():
        assert total <= 640 + 4000.0 * k / 1000.0
    # 20 000 B is 173 chunks of 115 + 30 + 13 = 158 B on the wire and one of 105 + 43:
    # 27 482 B, of which 640 leave at once and the rest at 4 kB/s: done at 6.71 s.
    wire = 173 * 158 + 148
    assert sent_by[6_700] < wire == sent_by[6_720]
    assert a.counters.bytes_sent == sent_by[9_990]


def test_control_messages_and_acks_go_before_long_transfers() -> None:
    opts = TransferOptions(rate_bytes_per_s=1000.0, burst_bytes=640)
    a = TransferEndpoint(opts)
    a.send(2, 1, bytes(10_000), 0)
    a.send(2, 3, b"origin", 0)
    first = a.poll(0)
    assert first[0].payload[1] & 0x3F == 3  # the short message first
    assert all(f.payload[1] & 0x3F == 1 for f in first[1:])


def test_dead_link_expires_after_bounded_retries() -> None:
    opts = TransferOptions(
        rate_bytes_per_s=1e9, burst_bytes=10**6, ack_timeout_ns=100 * MS, max_retries=3
    )
    a = TransferEndpoint(opts)
    t = a.send(9, 1, bytes(1000), 0)
    sent = []
    for k in range(0, 1000, 5):
        sent += a.poll(k * MS)
    # First pass 9 chunks; then, never acknowledged, 3 probes of the last chunk.
    assert len(sent) == 9 + 3
    assert a.failed == [(9, t)]
    assert a.counters.transfers_expired == 1
    assert a.in_flight == 0
    assert a.counters.chunks_resent == 3


def test_completed_transfer_is_acknowledged_again_not_delivered_again() -> None:
    a, b = TransferEndpoint(FAST), TransferEndpoint(FAST)
    a.send(2, 1, b"x" * 300, 0)
    chunks = a.poll(0)
    delivered = [b.on_payload(1, c.payload, 1) for c in chunks]
    assert sum(len(d) for d in delivered) == 1
    ack = b.poll(2)
    assert len(ack) == 1
    assert ack[0].payload[1] == ACK_KIND
    # The ACK is lost: the sender probes with the last chunk; the receiver re-acknowledges.
    probe = a.poll(200 * MS)
    assert len(probe) == 1
    assert probe[0].payload[4] == 2
    assert probe[0].payload[12] == 1
    assert b.on_payload(1, probe[0].payload, 201 * MS) == []
    assert b.counters.duplicates == 1
    for f in b.poll(202 * MS):
        a.on_payload(2, f.payload, 203 * MS)
    assert a.in_flight == 0
    assert a.counters.transfers_acked == 1


def test_selective_ack_resends_only_the_missing_chunks() -> None:
    a, b = TransferEndpoint(FAST), TransferEndpoint(FAST)
    a.send(2, 1, bytes(115 * 10), 0)
    chunks = a.poll(0)
    for i, c in enumerate(chunks):
        if i not in (2, 7):
            b.on_payload(1, c.payload, 1)
    (ack,) = b.poll(2)
    next_missing, bitmap = struct.unpack_from("<H", ack.payload, 13)[0], ack.payload[15:]
    assert next_missing == 2
    # Chunks 3..9 from bit 0: 3 4 5 6 received, 7 missing, 8 9 received.
    assert bitmap == bytes([0b1101111])
    a.on_payload(2, ack.payload, 3)
    resent = a.poll(4)
    assert [struct.unpack_from("<H", f.payload, 4)[0] for f in resent] == [2, 7]
    assert [f.payload[12] for f in resent] == [1, 1]  # pass 1
    for f in resent:
        b.on_payload(1, f.payload, 5)
    assert b.counters.messages_delivered == 1
    # The same (late) ACK of pass 0 again: no second resend.
    a.on_payload(2, ack.payload, 6)
    assert a.poll(7) == []


def test_corrupt_payloads_are_counted_and_skipped() -> None:
    b = TransferEndpoint(FAST)
    good = chunk_message(1, 1, b"hello", 115)[0]
    assert b.on_payload(1, good[:5], 0) == []  # shorter than the header
    assert b.on_payload(1, bytes([2]) + good[1:], 0) == []  # unknown version
    assert b.on_payload(1, good[:4] + struct.pack("<H", 3) + good[6:], 0) == []  # index 3 >= 1
    assert b.on_payload(1, bytes(129), 0) == []  # longer than a TUNNEL payload
    assert b.counters.corrupt == 4
    # A message failing its CRC-32 (chunk contents changed): dropped, the sender told (RESET).
    bad = good[:-1] + b"X"
    assert b.on_payload(1, bad, 0) == []
    assert b.counters.corrupt == 5
    (reset,) = b.poll(1)
    assert reset.payload[1] == ACK_KIND | 0x40
    assert b.on_payload(1, good, 2)[0].data == b"hello"


def test_incomplete_incoming_transfer_expires() -> None:
    opts = TransferOptions(reassembly_timeout_ns=1_000 * MS)
    b = TransferEndpoint(opts)
    first = chunk_message(1, 1, bytes(500), 115)[0]
    b.on_payload(1, first, 0)
    b.poll(999 * MS)
    assert b.counters.incoming_expired == 0
    b.poll(1_000 * MS)
    assert b.counters.incoming_expired == 1


def test_options_are_validated() -> None:
    with pytest.raises(ValueError, match="chunk_data_bytes"):
        TransferOptions(chunk_data_bytes=116).validate()
    with pytest.raises(ValueError, match="burst_bytes must hold one frame"):
        TransferOptions(burst_bytes=100).validate()
    with pytest.raises(ValueError, match="rate_bytes_per_s"):
        TransferOptions(rate_bytes_per_s=0).validate()
    with pytest.raises(ValueError, match="message kind"):
        TransferEndpoint().send(1, ACK_KIND, b"", 0)


def test_a_60_feature_submap_through_a_sik_budget() -> None:
    """31 379 B (layout: 33 + 6 + 96 + 4 x 60 + 8 + 4 x 123 + 4 x 123 x 124 / 2) in 273
    chunks, 43 118 B on the wire; at 4 kB/s after a 640 B burst: 10.62 s, plus one-way
    delays (20 ms each) of the last chunk and the ACK."""
    o = TransferOptions(rate_bytes_per_s=4000.0)
    a, b = TransferEndpoint(o), TransferEndpoint(o)
    a.send(2, 1, bytes(31_379), 0)
    in_transit: list[tuple[int, int, bytes]] = []
    done = None
    for k in range(0, 20_000, 10):
        now = k * MS
        in_transit += [(now + 20 * MS, 2, f.payload) for f in a.poll(now)]
        in_transit += [(now + 20 * MS, 1, f.payload) for f in b.poll(now)]
        for _, to, p in [x for x in in_transit if x[0] <= now]:
            if to == 2:
                b.on_payload(1, p, now)
            else:
                a.on_payload(2, p, now)
        in_transit = [x for x in in_transit if x[0] > now]
        if not a.in_flight:
            done = now
            break
    assert a.counters.chunks_sent == 273
    assert a.counters.bytes_sent == 31_379 + 273 * (13 + 30) == 43_118
    assert done is not None
    assert (43_118 - 640) / 4000.0 + 0.04 <= done / 1e9 <= (43_118 - 640) / 4000.0 + 0.07
