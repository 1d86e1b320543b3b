"""The fleet link against a hostile network: replays after a restart, a sender's clock
jump, floods of garbage, oversized transfers (issue 17, item 3)."""

from __future__ import annotations

import asyncio
import json
import random
import socket
import time
from pathlib import Path

import pytest

from cslam_hil.link.codec import CloseRequest
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.framing import TunnelFraming
from cslam_hil.link.signing_state import SigningStateFile
from cslam_hil.link.transfer import TransferEndpoint, TransferOptions
from cslam_hil.link.udp import SourceLimits, UdpLink

KEY = bytes(range(32))
UTC = 1_790_000_000 * 10**9
S = 10**9
pytestmark = pytest.mark.faults  # part of the fault suite (tests/faults/conftest.py)


def test_random_datagrams_count_as_garbage_and_cost_microseconds() -> None:
    rx = LinkEndpoint(9, 191, key=KEY)
    rng = random.Random(1)
    data = [rng.randbytes(1000) for _ in range(3000)]
    start = time.process_time()
    for d in data:
        assert rx.receive(d, 0, UTC) == []
    per_datagram_us = (time.process_time() - start) / len(data) * 1e6
    c = rx.framing.counters
    assert c.unsigned_rejected == 0  # random bytes are not "unsigned frames"
    assert c.corrupt == len(data)
    # Checked on the raw bytes (prefix, length): pymavlink's parser never sees them
    # (it took about 400 us a datagram here).
    assert per_datagram_us < 40


def test_forged_frames_are_rejected_before_parsing() -> None:
    rx = TunnelFraming(9, 191, key=KEY)
    forger = TunnelFraming(1, 191, key=bytes(32))
    frames = [forger.pack(9, bytes(100), UTC + i) for i in range(2000)]
    start = time.process_time()
    for f in frames:
        rx.unpack(f, UTC)
    assert (time.process_time() - start) / len(frames) * 1e6 < 40
    assert rx.counters.bad_signature == len(frames)


def test_a_frame_signed_years_ahead_does_not_lock_its_sender_out() -> None:
    rx = TunnelFraming(9, 191, key=KEY)
    future = TunnelFraming(1, 191, key=KEY).pack(9, b"x", UTC + 10 * 365 * 86400 * S)
    assert rx.unpack(future, UTC) == []
    assert rx.counters.future == 1
    sender = TunnelFraming(1, 191, key=KEY)
    for k in range(5):
        assert len(rx.unpack(sender.pack(9, b"ok", UTC + k * S), UTC + k * S)) == 1
    assert rx.counters.replayed == 0
    # Within the bound (a minute) a fast clock is taken, and costs at most that minute.
    ahead = TunnelFraming(2, 191, key=KEY).pack(9, b"x", UTC + 50 * S)
    assert len(rx.unpack(ahead, UTC)) == 1


def _accepting_run(rx: TunnelFraming, state: SigningStateFile) -> list[bytes]:
    """A sender's frames over 5 s, accepted by ``rx`` whose state is saved when due (and
    never at the end: the node is then killed)."""
    sender = TunnelFraming(1, 191, key=KEY)
    frames = []
    for k in range(50):
        utc = UTC + k * S // 10
        frame = sender.pack(9, bytes((k,)), utc)
        assert len(rx.unpack(frame, utc)) == 1
        state.save_if_due(rx, utc)
        frames.append(frame)
    return frames


def test_a_restarted_receiver_rejects_frames_it_accepted_before(tmp_path: Path) -> None:
    path = tmp_path / "signing.json"
    before = TunnelFraming(9, 191, key=KEY)
    frames = _accepting_run(before, SigningStateFile(path))
    saved = json.loads(path.read_text())
    assert saved["version"] == 1
    assert saved["streams"]  # written while running, not at a close
    # A new process, the same state file, frames captured in the last seconds replayed.
    after = TunnelFraming(9, 191, key=KEY)
    assert SigningStateFile(path).load(after)
    replay_utc = UTC + 6 * S
    assert [after.unpack(f, replay_utc) for f in frames] == [[]] * len(frames)
    assert after.counters.replayed == len(frames)
    # The real sender, restarted too, is heard again at once.
    fresh = TunnelFraming(1, 191, key=KEY).pack(9, b"new", replay_utc)
    assert len(after.unpack(fresh, replay_utc)) == 1


def test_a_restarted_sender_signs_after_its_saved_timestamp(tmp_path: Path) -> None:
    path = tmp_path / "signing.json"
    sender = TunnelFraming(1, 191, key=KEY)
    store = SigningStateFile(path)
    rx = TunnelFraming(9, 191, key=KEY)
    for k in range(20):
        assert len(rx.unpack(sender.pack(9, b"a", UTC + k * S // 10), UTC)) == 1
        store.save_if_due(sender, k)
    # Restarted on a clock that went back an hour: its frames must still be newer.
    again = TunnelFraming(1, 191, key=KEY)
    SigningStateFile(path).load(again)
    assert len(rx.unpack(again.pack(9, b"b", UTC - 3600 * S), UTC)) == 1


def test_a_damaged_state_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "signing.json"
    path.write_text('{"version": 1, "tx": "x"}')
    with pytest.raises(ValueError, match="remove the file") as info:
        SigningStateFile(path).load(TunnelFraming(9, 191, key=KEY))
    assert str(path) in str(info.value)
    assert not SigningStateFile(tmp_path / "none.json").load(TunnelFraming(9, 191, key=KEY))


def test_a_full_disk_does_not_stop_the_link(tmp_path: Path) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("")
    store = SigningStateFile(blocked / "signing.json")  # its directory is a file
    rx = TunnelFraming(9, 191, key=KEY)
    rx.unpack(TunnelFraming(1, 191, key=KEY).pack(9, b"x", UTC), UTC)
    store.save_if_due(rx, 0)
    store.save_if_due(rx, 1)  # within the retry pause: not tried again
    assert (store.saves, store.save_errors) == (0, 1)
    assert rx.state_due  # still due: the next try writes it


def _frames_from(sender: LinkEndpoint, message: CloseRequest, utc: int) -> list[bytes]:
    sender.send(250, message, 0)
    return [f for _, f in sender.poll(0, utc)]


def _node(got: list[Received], **options: object) -> UdpLink:
    """A node listening on loopback, signed, on the wall clocks."""
    return UdpLink(
        LinkEndpoint(250, 191, key=KEY),
        "udpin:127.0.0.1:0",
        got.append,
        time.monotonic_ns,
        time.time_ns,
        **options,  # type: ignore[arg-type]
    )


def test_replay_to_a_restarted_node_is_not_accepted_nor_answered(tmp_path: Path) -> None:
    """The node accepts a boat's frames, is restarted on the same state file; the same
    frames sent from another address are neither delivered nor acknowledged."""
    state = tmp_path / "node-signing.json"
    boat = LinkEndpoint(1, 191, key=KEY)
    captured = _frames_from(boat, CloseRequest(7, 8), time.time_ns())

    async def node_run(frames: list[bytes]) -> tuple[list[Received], dict[int, object], bytes]:
        got: list[Received] = []
        node = _node(got, state_path=state)
        await node.start()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        for f in frames:
            sock.sendto(f, ("127.0.0.1", node.local_port))
        await asyncio.sleep(0.3)
        answers = b""
        try:
            while True:
                answers += sock.recv(4096)
        except BlockingIOError:
            pass
        sock.close()
        routes = dict(node.routes)
        await node.close()
        return got, routes, answers

    got, routes, answers = asyncio.run(node_run(captured))
    assert [r.message for r in got] == [CloseRequest(7, 8)]
    assert 1 in routes
    assert answers
    got, routes, answers = asyncio.run(node_run(captured))
    assert got == []
    assert routes == {}
    assert answers == b""


def test_a_garbage_flood_is_limited_and_a_boat_still_gets_through() -> None:
    async def scenario() -> tuple[list[Received], UdpLink, float]:
        got: list[Received] = []
        node = _node(got, limits=SourceLimits(rejected_per_s=20, burst=50))
        await node.start()
        boat = UdpLink(
            LinkEndpoint(
                1, 191, TransferOptions(rate_bytes_per_s=1e6, burst_bytes=100_000), key=KEY
            ),
            f"udpout:127.0.0.1:{node.local_port}",
            lambda r: None,
            time.monotonic_ns,
            time.time_ns,
        )
        await boat.start()
        flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = random.Random(3)
        junk = [rng.randbytes(1000) for _ in range(64)]
        cpu = time.process_time()
        boat.send(250, CloseRequest(1, 2))
        for k in range(4000):
            flood.sendto(junk[k % 64], ("127.0.0.1", node.local_port))
            if k % 20 == 0:
                await asyncio.sleep(0)
        for _ in range(50):
            await asyncio.sleep(0.02)
            if got:
                break
        cpu = time.process_time() - cpu
        flood.close()
        await boat.close()
        await node.close()
        return got, node, cpu

    got, node, _cpu = asyncio.run(scenario())
    assert [r.message for r in got] == [CloseRequest(1, 2)]
    read = node.endpoint.framing.counters.corrupt
    assert read <= 70  # the burst, and a little refill: the rest was dropped unread
    assert node.stats.rate_limited >= node.stats.datagrams_received - read - 10 > 150
    assert node.endpoint.framing.counters.unsigned_rejected == 0


def test_a_transfer_longer_than_the_cap_is_refused_at_its_first_chunk() -> None:
    small = TransferOptions(rate_bytes_per_s=1e9, burst_bytes=1_000_000, max_message_bytes=2000)
    tx = TransferEndpoint(small)
    rx = TransferEndpoint(small)
    tx.send(9, 1, bytes(5000), 0)
    delivered = []
    for o in tx.poll(0):
        delivered += rx.on_payload(1, o.payload, 0)
    assert delivered == []
    assert rx.counters.oversized == 43  # every chunk but the (short) last one
    # Only the last chunk (55 bytes) waits, until the reassembly timeout.
    assert rx.counters.chunks_received == 1
    assert [len(c) for t in rx._in.values() for c in t.chunks.values()] == [55]
    tx.send(9, 1, bytes(1900), 0)
    for o in tx.poll(0):
        delivered += rx.on_payload(1, o.payload, 0)
    assert [len(d.data) for d in delivered] == [1900]


def test_a_source_reassembles_a_bounded_number_of_transfers() -> None:
    rx = TransferEndpoint(TransferOptions(max_inbound_per_source=2))
    for k in range(5):
        tx = TransferEndpoint(first_transfer=k)
        tx.send(9, 1, bytes(500), 0)
        first = tx.poll(0)[0]  # one chunk of each: five transfers started
        rx.on_payload(1, first.payload, k)
    assert rx.counters.incoming_expired == 3
    assert len(rx._in) == 2
