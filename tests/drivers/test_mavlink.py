"""MAVLink framing, mapping and tlogs, against pymavlink's own packer, decoder and mavutil."""

from __future__ import annotations

import collections
import contextlib
import math
import random
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as apm

from cslam_drivers.mavlink import (
    MavlinkDecoder,
    MavlinkFramer,
    MavlinkOptions,
    TlogStats,
    iter_tlog,
    read_tlog_capture,
    x25_crc,
)
from cslam_hil.messages import (
    Attitude,
    AutopilotTime,
    FixMode,
    FixQuality,
    GlobalPosition,
    GpsFix,
    LocalPosition,
    Message,
    Stamp,
)

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

STAMP = Stamp(11, 22)


def packer(system: int = 1, component: int = 1) -> Any:
    return apm.MAVLink(None, srcSystem=system, srcComponent=component)


def attitude(i: int) -> Any:
    return apm.MAVLink_attitude_message(1000 + i, 0.01 * i, -0.02 * i, 0.5, 0.1, 0.2, 0.3)


def frames(n: int, mav: Any | None = None, v1: bool = False) -> list[bytes]:
    mav = mav or packer()
    return [bytes(attitude(i).pack(mav, force_mavlink1=v1)) for i in range(n)]


def decode_all(data: bytes, splits: list[int] | None = None) -> tuple[list[Any], MavlinkFramer]:
    framer = MavlinkFramer()
    out: list[Any] = []
    if splits is None:
        out += framer.feed(data)
    else:
        pos = 0
        for n in splits:
            out += framer.feed(data[pos : pos + n])
            pos += n
        out += framer.feed(data[pos:])
    out += framer.flush()
    return out, framer


def test_crc_check_value() -> None:
    # CRC-16/MCRF4XX catalogue check value over "123456789".
    assert x25_crc(b"123456789") == 0x6F91


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc_equals_pymavlinks(data: bytes, seed: int) -> None:
    ref = apm._x25crc_slow(data)  # pymavlink's pure-Python CRC
    assert x25_crc(data) == ref.crc
    ref2 = apm._x25crc_slow()
    ref2.crc = seed
    ref2.accumulate(data)
    assert x25_crc(data, seed) == ref2.crc


@pytest.mark.parametrize("v1", [False, True])
def test_frames_packed_by_pymavlink_decode_to_the_same_fields(v1: bool) -> None:
    raw = frames(5, v1=v1)
    out, framer = decode_all(b"".join(raw))
    assert [f.raw for f in out] == raw
    assert all(f.version == (1 if v1 else 2) for f in out)
    ref = packer()
    for f, r in zip(out, raw, strict=True):
        assert f.message.to_dict() == ref.decode(bytearray(r)).to_dict()
        assert (f.system_id, f.component_id, f.msg_id) == (1, 1, 30)
    assert framer.stats.frames == 5
    assert framer.stats.errors == framer.stats.resyncs == 0


def test_v2_trailing_zero_truncation_is_undone() -> None:
    mav = packer()
    msg = apm.MAVLink_gps_raw_int_message(123, 3, 1, 2, 3, 100, 200, 300, 400, 10)
    raw = bytes(msg.pack(mav))
    assert raw[1] < 52  # pymavlink dropped the zero extension bytes
    (f,), _ = decode_all(raw)
    assert f.message.to_dict() == mav.decode(bytearray(raw)).to_dict()
    assert f.message.h_acc == 0
    assert f.message.satellites_visible == 10


def test_signed_frames_are_framed_with_their_signature() -> None:
    mav = packer()
    mav.signing.secret_key = bytes(range(32))
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 3
    mav.signing.timestamp = 1_000_000
    raw = frames(3, mav)
    assert all(len(r) == 12 + r[1] + 13 for r in raw)
    out, framer = decode_all(b"".join(raw))
    assert [f.signed for f in out] == [True] * 3
    assert [f.raw for f in out] == raw
    assert framer.stats.errors == 0


def test_resynchronizes_after_garbage_and_a_corrupt_frame() -> None:
    good = frames(16)
    corrupt = bytearray(good[2])
    corrupt[12] ^= 0x40  # one payload bit
    # A false start that claims 255 bytes, right before a good frame: it must cost one byte,
    # not the frame after it.
    false_start = b"\xfd\xff\x00\x00\x00\x01\x01"
    stream = (
        b"garbage\xfe"
        + good[0]
        + good[1]
        + bytes(corrupt)
        + false_start
        + good[3]
        + b"\x00" * 5
        + b"".join(good[4:])
    )
    out, framer = decode_all(stream)
    assert [f.raw for f in out] == good[:2] + good[3:]
    # The FE after "garbage" (a v1 start claiming 253 bytes) and the corrupt frame fail
    # their CRC; the false v2 start names message 0x1cfd, which the dialect lacks.
    assert framer.stats.error_kinds == {"crc": 2, "unknown_msgid": 1}
    # Three runs of skipped bytes: the leading garbage, the corrupt frame with the false start
    # after it, the zeros.
    assert framer.stats.resyncs == 3
    assert framer.stats.skipped_bytes == len(b"garbage\xfe") + len(corrupt) + len(false_start) + 5


def test_unknown_incompat_flags_are_rejected() -> None:
    raw = bytearray(frames(1)[0])
    raw[2] = 0x02
    out, framer = decode_all(bytes(raw) + frames(1)[0])
    assert len(out) == 1
    assert framer.stats.error_kinds == {"incompat_flags": 1}


@settings(max_examples=150, deadline=None)
@given(
    garbage=st.lists(st.binary(max_size=40), min_size=1, max_size=6),
    seed=st.integers(0, 2**32 - 1),
)
def test_random_garbage_never_raises_and_never_hides_good_frames(
    garbage: list[bytes], seed: int
) -> None:
    rng = random.Random(seed)
    good = frames(len(garbage) + 1, v1=bool(seed & 1))
    stream = bytearray()
    for g, f in zip(garbage, good, strict=False):
        # Garbage sometimes contains pieces of frames (mutated copies): the worst case.
        junk = bytearray(g)
        if rng.random() < 0.5:
            piece = bytearray(good[-1][: rng.randint(1, len(good[-1]))])
            piece[rng.randrange(len(piece))] ^= 1 << rng.randrange(8)
            junk += piece
        stream += junk + f
    stream += good[-1]
    whole, _ = decode_all(bytes(stream))
    splits = [rng.randint(0, 50) for _ in range(len(stream) // 10)]
    split, framer = decode_all(bytes(stream), splits)
    assert [f.raw for f in split] == [f.raw for f in whole]
    # Every good frame is found (each garbage run costs at most itself, never a frame).
    found = [f.raw for f in whole]
    assert found[-len(good) :] == good
    assert framer.stats.bytes_in == len(stream)


# --- mapping to our messages ----------------------------------------------------------


def decode_messages(*msgs: Any) -> list[Any]:
    mav = packer(7, 1)
    dec = MavlinkDecoder()
    return dec.feed(b"".join(bytes(m.pack(mav)) for m in msgs), STAMP)


def test_gps_raw_int_maps_to_a_fix() -> None:
    msg = apm.MAVLink_gps_raw_int_message(
        1_700_000_000_123_456, 6, 473977418, 85455939, 488_123, 121, 200, 1234, 27_050, 17
    )
    (fix,) = decode_messages(msg)
    assert isinstance(fix, GpsFix)
    assert fix.lat_deg == pytest.approx(47.3977418, abs=1e-12)
    assert fix.lon_deg == pytest.approx(8.5455939, abs=1e-12)
    assert fix.alt_msl_m == pytest.approx(488.123)
    assert fix.quality is FixQuality.RTK_FIXED
    assert fix.mode is FixMode.FIX_3D
    assert fix.hdop == pytest.approx(1.21)
    assert fix.speed_mps == pytest.approx(12.34)
    assert fix.track_true_deg == pytest.approx(270.5)
    assert fix.num_satellites == 17
    assert fix.device_ns == 1_700_000_000_123_456_000
    assert fix.sentence == "GPS_RAW_INT"
    assert (fix.host_mono_ns, fix.host_utc_ns) == (11, 22)


def test_gps_raw_int_unknowns_are_none() -> None:
    msg = apm.MAVLink_gps_raw_int_message(
        5_000_000, 1, 0, 0, 0, 0xFFFF, 0xFFFF, 0xFFFF, 0xFFFF, 255
    )
    (fix,) = decode_messages(msg)
    assert fix.hdop is None
    assert fix.speed_mps is None
    assert fix.track_true_deg is None
    assert fix.num_satellites is None
    assert fix.device_ns is None  # 5 s is boot time, not UNIX time
    assert not fix.valid


def test_gps_input_honours_ignore_flags_and_gps_week_time() -> None:
    # Week 2000, 0 ms = 1980-01-06 + 2000 weeks = UNIX 1525564800 in GPS seconds; UTC is
    # 18 leap seconds behind: 2018-05-05 23:59:42 UTC.
    msg = apm.MAVLink_gps_input_message(
        0,
        0,
        1 | 2,
        0,
        2000,
        3,
        476100000,
        -1223400000,
        5.0,
        0.9,
        1.2,
        3.0,
        4.0,
        0.1,
        0.2,
        1.5,
        2.5,
        9,
    )
    (fix,) = decode_messages(msg)
    assert fix.device_ns == 1_525_564_782 * 1_000_000_000
    assert fix.alt_msl_m is None  # ignore flag 1
    assert fix.hdop is None  # ignore flag 2
    assert fix.speed_mps == pytest.approx(5.0)
    assert fix.track_true_deg == pytest.approx(math.degrees(math.atan2(4.0, 3.0)))
    assert fix.lat_deg == pytest.approx(47.61)
    assert fix.sentence == "GPS_INPUT"


def test_global_and_local_position_attitude_and_time() -> None:
    out = decode_messages(
        apm.MAVLink_global_position_int_message(
            2500, 476100000, -1223400000, 12_000, -3_000, 150, -250, 30, 9_000
        ),
        apm.MAVLink_global_position_int_message(2600, 0, 0, 0, 0, 0, 0, 0, 0xFFFF),
        apm.MAVLink_local_position_ned_message(2700, 1.5, -2.5, 0.25, 0.1, 0.2, -0.3),
        apm.MAVLink_system_time_message(1_700_000_000_000_000, 2800),
        apm.MAVLink_system_time_message(0, 2900),
    )
    gp, gp_unknown, local, t, t_unknown = out
    assert isinstance(gp, GlobalPosition)
    assert gp.alt_msl_m == pytest.approx(12.0)
    assert gp.relative_alt_m == pytest.approx(-3.0)
    assert gp.velocity_ned_mps == pytest.approx((1.5, -2.5, 0.3))
    assert gp.heading_rad == pytest.approx(math.radians(90.0))
    assert gp.time_boot_ns == 2_500_000_000
    assert gp_unknown.heading_rad is None
    assert isinstance(local, LocalPosition)
    assert local.position_ned_m == (1.5, -2.5, 0.25)
    assert local.system_id == 7
    assert isinstance(t, AutopilotTime)
    assert t.time_unix_ns == 1_700_000_000_000_000_000
    assert t.time_boot_ns == 2_800_000_000
    assert t_unknown.time_unix_ns is None


def test_attitude_quaternion_matches_the_euler_angles() -> None:
    roll, pitch, yaw = 0.1, -0.2, 2.5
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
    (att,) = decode_messages(apm.MAVLink_attitude_quaternion_message(10, *q, 0.0, 0.0, 0.0))
    assert isinstance(att, Attitude)
    assert att.roll_rad == pytest.approx(roll, abs=1e-6)
    assert att.pitch_rad == pytest.approx(pitch, abs=1e-6)
    assert att.yaw_rad == pytest.approx(yaw, abs=1e-6)
    assert att.source == "ATTITUDE_QUATERNION"


def test_system_filter() -> None:
    mav1, mav2 = packer(1, 1), packer(2, 1)
    data = bytes(attitude(0).pack(mav1)) + bytes(attitude(1).pack(mav2))
    dec = MavlinkDecoder(MavlinkOptions(system_id=2))
    (att,) = dec.feed(data, STAMP)
    assert att.time_boot_ns == 1001 * 1_000_000
    with pytest.raises(ValueError, match="system_id"):
        MavlinkOptions(system_id=300).validate()
    with pytest.raises(ValueError, match="dialect"):
        MavlinkDecoder(MavlinkOptions(dialect="no_such_dialect"))


# --- tlog files ---------------------------------------------------------------------


def make_tlog(raw: list[bytes], t0_us: int, little_endian: bool = False) -> bytes:
    fmt = "<Q" if little_endian else ">Q"
    return b"".join(struct.pack(fmt, t0_us + 20_000 * i) + r for i, r in enumerate(raw))


@pytest.mark.parametrize("little_endian", [False, True])
def test_tlog_records_and_byte_order(little_endian: bool) -> None:
    raw = frames(10)
    records = list(iter_tlog(make_tlog(raw, 1_683_220_541_055_000, little_endian)))
    assert [r.data for r in records] == raw
    assert [r.time_us for r in records] == [1_683_220_541_055_000 + 20_000 * i for i in range(10)]


def test_tlog_with_a_torn_record_recovers_the_next_ones() -> None:
    raw = frames(8)
    data = bytearray(make_tlog(raw, 1_600_000_000_000_000))
    record = 8 + len(raw[0])
    # Tear record 3: its frame loses 5 bytes, as a writer that died mid-frame leaves it.
    start = 3 * record + 8
    del data[start + 10 : start + 15]
    stats = TlogStats()
    records = list(iter_tlog(bytes(data), stats))
    assert stats.resyncs == 1
    dec = MavlinkDecoder()
    out = [m for r in records for m in dec.feed(r.data, STAMP)]
    assert [m.time_boot_ns // 1_000_000 - 1000 for m in out] == [0, 1, 2, 4, 5, 6, 7]
    assert dec.stats.errors >= 1


def test_ardusub_tlog_is_read_to_the_end_as_pymavlink_reads_it(shared_data: Path) -> None:
    path = shared_data / "mavlink" / "ardusub" / "small.tlog"
    stats = TlogStats()
    records = list(iter_tlog(path.read_bytes(), stats))
    assert stats.records == 35916  # SOURCE.txt: 35916 MAVLink2 messages
    assert stats.resyncs == 0
    assert stats.trailing_bytes == 0
    assert sum(8 + len(r.data) for r in records) == path.stat().st_size

    messages, ref, dec = _decode_like_pymavlink(records)
    assert len(ref) == 35912
    assert dec.stats.error_kinds == {"crc": 4}  # the 4 frames pymavlink rejects as BAD_DATA
    kinds = collections.Counter(
        (type(m).__name__, getattr(m, "source", "") or getattr(m, "sentence", "")) for m in messages
    )
    assert kinds[("Attitude", "ATTITUDE")] == 5245
    assert kinds[("GpsFix", "GPS_RAW_INT")] == 528
    assert kinds[("GpsFix", "GPS_INPUT")] == 1011
    assert kinds[("GlobalPosition", "GLOBAL_POSITION_INT")] == 792
    gps = [m for m in messages if isinstance(m, GlobalPosition)]
    ref_gp = [m for m in ref if m.get_type() == "GLOBAL_POSITION_INT"]
    assert [g.lat_deg for g in gps] == [m.lat * 1e-7 for m in ref_gp]
    assert [g.lon_deg for g in gps] == [m.lon * 1e-7 for m in ref_gp]


def test_repository_tlog_and_stream_decode_as_pymavlink_decodes_them(test_data: Path) -> None:
    # tests/data/tlog: records 20000-20599 of the ArduSub tlog; tests/data/mavlink: their
    # frames without the record times.
    stats = TlogStats()
    records = list(iter_tlog((test_data / "tlog" / "good.tlog").read_bytes(), stats))
    assert (stats.records, stats.resyncs, stats.trailing_bytes) == (600, 0, 0)
    messages, ref, dec = _decode_like_pymavlink(records)
    assert len(ref) == 600
    assert dec.stats.errors == 0
    gps = [m for m in messages if isinstance(m, GlobalPosition)]
    ref_gp = [m for m in ref if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(gps) == len(ref_gp) > 10
    assert [(g.lat_deg, g.lon_deg) for g in gps] == [(m.lat * 1e-7, m.lon * 1e-7) for m in ref_gp]
    att = [m for m in messages if isinstance(m, Attitude) and m.source == "ATTITUDE"]
    ref_att = [m for m in ref if m.get_type() == "ATTITUDE"]
    assert [a.yaw_rad for a in att] == [m.yaw for m in ref_att]
    # The same frames as one byte stream (no record boundaries) decode to the same messages.
    stream = MavlinkDecoder()
    data = (test_data / "mavlink" / "good.bin").read_bytes()
    assert data == b"".join(r.data for r in records)
    assert stream.feed(data, STAMP) + stream.flush(STAMP) == [
        m for r in records for m in MavlinkDecoder().feed(r.data, STAMP)
    ]


def _decode_like_pymavlink(records: list[Any]) -> tuple[list[Message], list[Any], MavlinkDecoder]:
    """Decode tlog records (each stamped with its time) and compare every frame's fields
    with pymavlink's own decoder on the record: our messages, pymavlink's, the decoder."""
    got: list[Any] = []
    dec = MavlinkDecoder(on_frame=lambda f: got.append(f.message))
    messages = [m for r in records for m in dec.feed(r.data, Stamp(r.time_us, r.time_us))]
    mav = packer()
    ref = []
    for r in records:
        with contextlib.suppress(apm.MAVError):
            ref.append(mav.decode(bytearray(r.data)))
    assert len(got) == len(ref)
    assert collections.Counter(m.get_type() for m in got) == collections.Counter(
        m.get_type() for m in ref
    )
    for ours, theirs in zip(got, ref, strict=True):
        assert ours.to_dict() == theirs.to_dict()
    return messages, ref, dec


def test_pymavlink_capture_with_short_frames_yields_no_false_messages(shared_data: Path) -> None:
    path = shared_data / "mavlink" / "pymavlink" / "capture.mavlink"
    capture = read_tlog_capture(path)
    # Little-endian times: the first record is in December 2012.
    assert capture.start_utc_ns is not None
    assert 1_354_000_000 < capture.start_utc_ns / 1e9 < 1_357_000_000
    assert capture.total_bytes + 8 * len(capture) == path.stat().st_size
    dec = MavlinkDecoder()
    out = [m for c in capture for m in dec.feed(c.data, STAMP)]
    # Its writer logged each frame cut short (its length byte counts the whole frame), so no
    # CRC holds; pymavlink's mavutil finds no valid message in it either.
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    valid = 0
    while (m := conn.recv_match()) is not None:
        valid += m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN")
    conn.close()
    assert valid == 0
    assert out == []
    assert dec.stats.frames == 0
    assert dec.stats.errors > 1000
