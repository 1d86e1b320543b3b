"""TUNNEL framing and MAVLink 2 signing, checked against pymavlink's own parser and signer."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from cslam_hil.link.framing import (
    DEFAULT_PAYLOAD_TYPE,
    Heartbeat,
    Tunnel,
    TunnelFraming,
    read_key_file,
    signing_timestamp,
)

KEY = bytes(range(32))
UTC = 1_790_000_000 * 10**9  # 2026


def test_signing_timestamp_epoch() -> None:
    assert signing_timestamp(1_420_070_400 * 10**9) == 0
    assert signing_timestamp(1_420_070_401 * 10**9) == 100_000  # 10 us units


def test_frames_are_signed_mavlink2_tunnels_that_pymavlink_accepts() -> None:
    framing = TunnelFraming(3, 191, key=KEY)
    frame = framing.pack(250, b"\x01\x02\x00", UTC)
    assert frame[0] == 0xFD
    assert frame[2] & 0x01
    assert frame[5:7] == bytes((3, 191))
    assert int.from_bytes(frame[7:10], "little") == 385
    # An independent check: pymavlink with the same key verifies the signature.
    ref = mavlink2.MAVLink(None)
    ref.signing.secret_key = KEY
    (m,) = ref.parse_buffer(frame) or []
    assert isinstance(m, mavlink2.MAVLink_tunnel_message)
    assert m._signed
    assert (m.target_system, m.payload_type, m.payload_length) == (250, DEFAULT_PAYLOAD_TYPE, 3)
    assert bytes(m.payload[:3]) == b"\x01\x02\x00"
    ts = int.from_bytes(frame[-12:-6], "little")
    assert ts >= signing_timestamp(UTC)


def test_frames_signed_by_pymavlink_are_accepted() -> None:
    out = io.BytesIO()
    sender = mavlink2.MAVLink(out, srcSystem=4, srcComponent=1)
    sender.signing.secret_key = KEY
    sender.signing.sign_outgoing = True
    sender.signing.timestamp = signing_timestamp(UTC)
    sender.tunnel_send(9, 0, DEFAULT_PAYLOAD_TYPE, 2, [7, 8] + [0] * 126)
    sender.heartbeat_send(18, 8, 0, 0, 4)
    rx = TunnelFraming(9, 191, key=KEY)
    got = rx.unpack_stream(out.getvalue(), UTC)
    assert got == [Tunnel(4, 1, 9, b"\x07\x08"), Heartbeat(4, 1)]


def test_unsigned_bad_signature_replayed_corrupt_and_foreign_frames_are_counted() -> None:
    rx = TunnelFraming(9, 191, key=KEY)
    good = TunnelFraming(1, 191, key=KEY)
    frame = good.pack(9, b"ok", UTC)
    assert len(rx.unpack(frame, UTC)) == 1
    assert rx.unpack(frame, UTC) == []  # the same frame again: a replay
    assert rx.counters.replayed == 1
    unsigned = TunnelFraming(1, 192).pack(9, b"x", UTC)
    assert rx.unpack(unsigned, UTC) == []
    assert rx.counters.unsigned_rejected == 1
    forged = TunnelFraming(1, 193, key=bytes(32)).pack(9, b"x", UTC)
    assert rx.unpack(forged, UTC) == []
    assert rx.counters.bad_signature == 1
    # A forged frame does not lock the real stream out (its timestamp is not recorded).
    assert len(rx.unpack(good.pack(9, b"again", UTC), UTC)) == 1
    # A new stream more than a minute behind our time is a replay of an old capture.
    old = TunnelFraming(2, 191, key=KEY).pack(9, b"x", UTC - 61 * 10**9)
    assert rx.unpack(old, UTC) == []
    assert rx.counters.replayed == 2
    flipped = bytearray(good.pack(9, b"abc", UTC))
    flipped[12] ^= 0x40  # a payload byte: checked on the raw bytes, the signature fails
    assert rx.unpack(bytes(flipped), UTC) == []
    assert rx.counters.bad_signature == 2
    assert rx.unpack(good.pack(8, b"abc", UTC), UTC) == []
    assert rx.counters.not_for_us == 1
    assert rx.unpack(frame[:20], UTC) == []
    assert rx.counters.corrupt == 1
    other = TunnelFraming(1, 194, payload_type=40000, key=KEY).pack(9, b"x", UTC)
    assert rx.unpack(other, UTC) == []
    assert rx.counters.not_for_us == 2
    assert rx.counters.tunnels_received == 2


def test_without_a_key_signatures_are_not_checked() -> None:
    rx = TunnelFraming(9, 191)
    assert len(rx.unpack(TunnelFraming(1, 191, key=KEY).pack(0, b"x", UTC), UTC)) == 1
    assert len(rx.unpack(TunnelFraming(1, 191).pack(9, b"y", UTC), UTC)) == 1


def test_key_files(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    assert read_key_file(raw) == KEY
    hexed = tmp_path / "hex.key"
    hexed.write_text(KEY.hex() + "\n")
    assert read_key_file(hexed) == KEY
    short = tmp_path / "short.key"
    short.write_bytes(b"secret")
    with pytest.raises(ValueError, match="32 raw bytes or 64 hexadecimal digits, got 6"):
        read_key_file(short)
    with pytest.raises(ValueError, match="cannot read key file"):
        read_key_file(tmp_path / "missing.key")


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="private type"):
        TunnelFraming(1, 1, payload_type=100)
    with pytest.raises(ValueError, match="32 bytes"):
        TunnelFraming(1, 1, key=b"short")
    with pytest.raises(ValueError, match="at most 128"):
        TunnelFraming(1, 1).pack(2, bytes(129), UTC)


def test_garbage_never_raises_and_is_counted() -> None:
    """Random datagrams and valid frames with random bytes changed: no exception, nothing
    delivered that was not sent."""
    import random

    from cslam_hil.link.codec import CloseRequest
    from cslam_hil.link.endpoint import LinkEndpoint

    rng = random.Random(7)
    rx = LinkEndpoint(9, 191, key=KEY)
    tx = LinkEndpoint(1, 191, key=KEY)
    tx.send(9, CloseRequest(1, 2), 0)
    _heartbeat, (_, frame) = tx.poll(0, UTC)
    delivered = []
    for k in range(2000):
        if k % 2:
            data = rng.randbytes(rng.randrange(1, 300))
        else:
            b = bytearray(frame)
            for _ in range(rng.randrange(1, 4)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b)
        delivered += rx.receive(data, k, UTC)
    # A change may leave the frame as it was (a byte set to its own value): the real
    # message then arrives, once (its copies are replays).
    assert [r.message for r in delivered] in ([], [CloseRequest(1, 2)])
    c = rx.framing.counters
    assert c.corrupt + c.bad_signature + c.unsigned_rejected + c.not_for_us > 1000
