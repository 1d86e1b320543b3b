"""KVH DSP-1750/1760 binary frames: layout, CRC-32/MPEG-2, status bits, sequence gaps, and
the real 1750 recording (decoded text, re-encoded to the documented binary layout)."""

from __future__ import annotations

import dataclasses
import itertools
import math
import random
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.records import Schema

from cslam_drivers.fog.protocol import (
    FRAME_BYTES,
    HEADER,
    AngleUnit,
    KvhConfig,
    KvhDecoder,
    KvhOutput,
    crc32_mpeg2,
    encode_kvh,
    parse_kvh,
)
from cslam_drivers.framing import ParseError
from cslam_hil.messages import ImuBatch, ImuSample, Message, Stamp
from cslam_hil.recording.imu_record import IMU_BATCH_SCHEMA, SCHEMA_NAME, encode_imu_batches
from cslam_hil.recording.view_decoder import decode_record

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

STAMP = Stamp(host_mono_ns=3, host_utc_ns=4)


def test_crc32_mpeg2_check_value() -> None:
    # The catalogue check value of CRC-32/MPEG-2 over "123456789".
    assert crc32_mpeg2(b"123456789") == 0x0376E6E7


def test_frame_layout_is_big_endian_as_documented() -> None:
    frame = encode_kvh((0.5, -0.25, 1.0), (0.0, 0.0, -1.0), 0x77, 5, 2345)
    assert len(frame) == FRAME_BYTES
    assert frame[:4] == bytes.fromhex("fe81ff55")
    assert frame[4:8] == bytes.fromhex("3f000000")  # 0.5 as float32 BE
    assert frame[28] == 0x77
    assert frame[29] == 5
    assert frame[30:32] == (2345).to_bytes(2, "big")
    s = parse_kvh(frame, STAMP, KvhConfig(temperature_hundredths=True))
    assert s.delta_angle_rad == (0.5, -0.25, 1.0)
    assert s.angular_rate_radps is None
    assert s.acceleration_mps2 == (0.0, 0.0, -9.80665)
    assert s.gyro_valid == (True, True, True)
    assert s.accel_valid == (True, True, True)
    assert s.temperature_c == pytest.approx(23.45)
    rate = parse_kvh(frame, STAMP, KvhConfig(output=KvhOutput.RATE, angle_unit=AngleUnit.DEG))
    assert rate.angular_rate_radps == pytest.approx(
        (math.radians(0.5), math.radians(-0.25), math.radians(1.0))
    )
    assert rate.temperature_c == 2345.0


def test_status_bits_and_rejections() -> None:
    frame = encode_kvh((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0b0100101, 0, 20)
    s = parse_kvh(frame, STAMP)
    assert s.gyro_valid == (True, False, True)
    assert s.accel_valid == (False, True, False)
    with pytest.raises(ParseError, match="CRC"):
        parse_kvh(frame[:10] + b"\x01" + frame[11:], STAMP)
    with pytest.raises(ParseError, match="status"):
        parse_kvh(encode_kvh((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0x08, 0, 0), STAMP)
    with pytest.raises(ParseError, match="36"):
        parse_kvh(frame[:-1], STAMP)


def test_sequence_gaps_are_counted_across_the_wrap() -> None:
    seqs = [125, 126, 127, 0, 3, 4, 100]
    data = b"".join(encode_kvh((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0x77, q, 0) for q in seqs)
    dec = KvhDecoder()
    out = dec.feed(data, STAMP)
    assert [m.missed_before for m in out if isinstance(m, ImuSample)] == [0, 0, 0, 0, 2, 0, 95]
    assert dec.missed_frames == 97


def test_corrupted_frame_is_an_error_and_the_next_one_is_found() -> None:
    frames = [encode_kvh((0.1 * i, 0.0, 0.0), (0.0, 0.0, 1.0), 0x77, i, 0) for i in range(6)]
    broken = bytearray(frames[2])
    broken[7] ^= 0x40
    data = frames[0] + frames[1] + bytes(broken) + b"\x12\xfe\x81" + b"".join(frames[3:])
    dec = KvhDecoder()
    out = dec.feed(data, STAMP) + dec.flush(STAMP)
    assert [m.sequence for m in out if isinstance(m, ImuSample)] == [0, 1, 3, 4, 5]
    assert dec.stats.errors == 1
    assert dec.stats.resyncs == 1
    assert dec.missed_frames == 1


def _recording_as_frames(path: Path) -> tuple[bytes, list[int]]:
    """The recorded deltas (the logging script printed degrees per sample, whatever its
    label says: they sum to its 'angle (deg)' column) re-encoded as the unit sends them in
    delta-angle, degree mode."""
    frames = []
    counters = []
    for line in path.read_text().splitlines():
        p = line.split()
        status = 0x77 if p[3] == "unknown" else int(p[3], 2)
        counter = int(p[1])
        counters.append(counter)
        delta = (float(p[6]), float(p[7]), float(p[8]))
        frames.append(encode_kvh(delta, (0.0, 0.0, 1.0), status, counter % 128, 30))
    return b"".join(frames), counters


def test_kvh_1750_recording_integrates_to_the_documented_angle(shared_data: Path) -> None:
    data, counters = _recording_as_frames(shared_data / "kvh_fog_1750" / "kvh_direct_imu_delta.log")
    dec = KvhDecoder(KvhConfig(output=KvhOutput.DELTA_ANGLE, angle_unit=AngleUnit.DEG))
    rng = random.Random(1750)
    out: list[Message] = []
    pos = 0
    while pos < len(data):
        step = rng.randint(1, 5000)
        out += dec.feed(data[pos : pos + step], STAMP)
        pos += step
    samples = [m for m in out if isinstance(m, ImuSample)]
    assert len(samples) == 31005
    assert dec.stats.errors == 0
    assert all(s.gyro_valid == (True, True, True) for s in samples)
    angle_x = 0.0
    peak = 0.0
    for s in samples:
        assert s.delta_angle_rad is not None
        angle_x += s.delta_angle_rad[0]
        peak = max(peak, angle_x)
    # SOURCE.txt: the +180 deg turn about X integrates to ~173 deg with the nominal 1000 Hz
    # the script assumed; the unit ran at 962.4 Hz, and rescaling by 1000/962.4 recovers 180.
    assert math.degrees(peak) == pytest.approx(173.0, abs=0.1)
    assert math.degrees(peak) * 1000.0 / 962.4 == pytest.approx(180.0, abs=0.5)
    # The counter's jumps (mod 128) are the frames the sequence says were lost.
    expected_missed = sum(b - a - 1 for a, b in itertools.pairwise(counters))
    assert dec.missed_frames == expected_missed > 0


def _merge(frames: list[ImuSample]) -> ImuSample:
    """The reference merge of one read's delta-angle samples: the deltas summed in frame
    order, gyro valid where every frame says so, the frames beyond one counted as missed."""
    d = [0.0, 0.0, 0.0]
    for m in frames:
        assert m.delta_angle_rad is not None
        d = [d[k] + m.delta_angle_rad[k] for k in range(3)]
    last = frames[-1]
    return dataclasses.replace(
        last,
        delta_angle_rad=(d[0], d[1], d[2]),
        gyro_valid=tuple(all(m.gyro_valid[k] for m in frames) for k in range(3)),  # type: ignore[arg-type]
        missed_before=sum(m.missed_before for m in frames) + len(frames) - 1,
    )


@pytest.mark.parametrize(
    "config",
    [
        KvhConfig(),
        KvhConfig(angle_unit=AngleUnit.DEG, temperature_hundredths=True, fahrenheit=True),
        KvhConfig(accelerometers=False),
    ],
)
def test_feed_batch_matches_feed_and_per_frame_merge(config: KvhConfig) -> None:
    # The same stream (good frames, a sequence gap, a corrupted CRC at a frame boundary,
    # garbage, a bad status byte, chunks split mid-frame) through feed and feed_batch:
    # identical samples, stats and gap counts; merged() equals the reference merge of the
    # per-frame samples, float for float; the record's columns equal the samples' fields.
    rng = random.Random(7)
    stream = bytearray()
    seq = 0
    for i in range(60):
        rot = (rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3))
        acc = (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), 1.0 + rng.uniform(-0.1, 0.1))
        status = 0x77 if i % 11 else 0x75
        frame = bytearray(encode_kvh(rot, acc, status, seq, 2150 + i))
        if i == 20:
            frame[10] ^= 0xFF  # CRC fails
        if i == 30:
            stream += b"\x01\x02garbage"
        if i == 40:
            frame = bytearray(encode_kvh(rot, acc, 0x08, seq, 0))  # status bit 3 set
        stream += frame
        seq = (seq + (3 if i == 15 else 1)) % 128
    chunks = [bytes(stream[i : i + 250]) for i in range(0, len(stream), 250)]
    a, b = KvhDecoder(config), KvhDecoder(config)
    n_total = 0
    for k, chunk in enumerate(chunks):
        stamp = Stamp(host_mono_ns=1000 + k, host_utc_ns=2000 + k)
        per_frame = a.feed(chunk, stamp)
        frames = b.feed_batch(chunk, stamp)
        assert frames.samples() == per_frame
        assert len(frames) == len(per_frame)
        n_total += len(frames)
        if per_frame:
            merged = frames.merged()
            expected = per_frame[0] if len(per_frame) == 1 else _merge(per_frame)
            assert merged == expected
            _assert_record_holds(frames_of=[frames], samples=per_frame)
    assert n_total == 58  # 60 frames less the CRC-failed and the bad-status one
    assert a.stats == b.stats
    assert a.missed_frames == b.missed_frames == 2 + 1 + 1
    assert a.stats.errors == b.stats.errors


# --- the bulk path against the plain per-frame loop ----------------------------------------


def _decode_both(data: bytes, cuts: list[int], config: KvhConfig | None = None) -> None:
    """``data`` cut at ``cuts`` through a bulk and a per-frame decoder: the same samples in
    every chunk, the same stats, error kinds, resyncs and gap counts."""
    config = config or KvhConfig()
    plain, bulk = KvhDecoder(config, bulk=False), KvhDecoder(config)
    assert bulk.bulk
    assert not plain.bulk
    edges = [0, *sorted(c for c in cuts if 0 < c < len(data)), len(data)]
    for k, (a, b) in enumerate(itertools.pairwise(edges)):
        stamp = Stamp(host_mono_ns=10 + k, host_utc_ns=20 + k)
        want = plain.feed_batch(data[a:b], stamp)
        got = bulk.feed_batch(data[a:b], stamp)
        assert got == want
    assert bulk.flush(STAMP) == plain.flush(STAMP) == []
    assert bulk.stats == plain.stats
    assert bulk.missed_frames == plain.missed_frames


def test_bulk_matches_per_frame_on_the_1750_recording(shared_data: Path) -> None:
    data, _ = _recording_as_frames(shared_data / "kvh_fog_1750" / "kvh_direct_imu_delta.log")
    rng = random.Random(1760)
    cuts = list(itertools.accumulate(rng.randint(1, 5000) for _ in range(len(data) // 2500)))
    _decode_both(data, cuts, KvhConfig(angle_unit=AngleUnit.DEG))


_FRAME_SPEC = st.tuples(
    st.tuples(*[st.floats(width=32, allow_nan=True, allow_infinity=True)] * 3),
    st.sampled_from([0x77, 0x77, 0x77, 0x75, 0x08, 0x80, 0x07]),
    st.sampled_from([None, None, None, 5, 127, 128, 200]),  # None: the running counter
    st.sampled_from(["keep", "keep", "keep", "keep", "flip", "cut", "junk", "header"]),
    st.integers(0, 35 * 8 - 1),
)


@settings(max_examples=200, deadline=None)
@given(
    specs=st.lists(_FRAME_SPEC, max_size=120),
    cuts=st.lists(st.integers(0, 120 * 40), max_size=30),
)
def test_bulk_matches_per_frame_on_corrupted_streams(
    specs: list[tuple[tuple[float, float, float], int, int | None, str, int]], cuts: list[int]
) -> None:
    # Frames with bad status bytes, out-of-range counters, non-finite values, flipped bits,
    # cut short, followed by junk or by a stray header, cut into chunks anywhere.
    stream = bytearray()
    for i, (rot, status, seq, damage, bit) in enumerate(specs):
        frame = bytearray(
            encode_kvh(rot, (0.0, 0.0, 1.0), status, i % 128 if seq is None else seq, 25)
        )
        if damage == "flip":
            frame[bit // 8] ^= 1 << (bit % 8)
        elif damage == "cut":
            frame = frame[: bit % 36]
        elif damage == "junk":
            frame += bytes([bit % 256, 0xFE, 0x81, bit % 7])
        elif damage == "header":
            frame += HEADER
        stream += frame
    _decode_both(bytes(stream), cuts)


_CONFIGS = st.builds(
    KvhConfig,
    output=st.sampled_from(list(KvhOutput)),
    angle_unit=st.sampled_from(list(AngleUnit)),
    accelerometers=st.booleans(),
    temperature_hundredths=st.booleans(),
    fahrenheit=st.booleans(),
)
_FINITE32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(
    config=_CONFIGS,
    reads=st.lists(
        st.lists(
            st.tuples(
                st.tuples(_FINITE32, _FINITE32, _FINITE32),
                st.tuples(_FINITE32, _FINITE32, _FINITE32),
                st.integers(0, 255).filter(lambda s: not s & 0x88),
                st.integers(-32768, 32767),
            ),
            max_size=12,
        ),
        max_size=12,
    ),
)
def test_batch_record_holds_the_samples(
    config: KvhConfig,
    reads: list[list[tuple[tuple[float, float, float], tuple[float, float, float], int, int]]],
) -> None:
    # Reads of 0..12 frames (any finite float32, -0.0 and extremes included) through the
    # decoder; the recording's protobuf record of the batches, decoded from its own
    # schema, holds every field of the per-frame messages, float for float.
    dec = KvhDecoder(config)
    frames = []
    seq = 0
    for k, read in enumerate(reads):
        data = b""
        for rot, acc, status, temp in read:
            data += encode_kvh(rot, acc, status, seq, temp)
            seq = (seq + 1 + k % 3) % 128
        frames.append(dec.feed_batch(data, Stamp(host_mono_ns=k * 10**7, host_utc_ns=10**18 + k)))
    assert sum(len(f) for f in frames) == sum(len(r) for r in reads)
    _assert_record_holds(frames, [s for f in frames for s in f.samples()])


def _assert_record_holds(frames_of: list[ImuBatch], samples: list[ImuSample]) -> None:
    """The ``cslam.ImuBatch`` record of ``frames_of`` decodes to the fields of
    ``samples`` (the same frames as messages)."""
    schema = Schema(id=1, name=SCHEMA_NAME, encoding="protobuf", data=IMU_BATCH_SCHEMA)
    rec = decode_record(schema, "protobuf", encode_imu_batches("fog", frames_of))
    assert rec.sensor == "fog"
    assert list(rec.host_mono_ns) == [m.host_mono_ns for m in samples]
    assert list(rec.host_utc_ns) == [m.host_utc_ns for m in samples]
    assert list(rec.device_ns) == []  # KVH frames carry no time
    rot = [m.delta_angle_rad or m.angular_rate_radps for m in samples]
    assert [list(rec.rotation_x), list(rec.rotation_y), list(rec.rotation_z)] == [
        [r[k] for r in rot]  # type: ignore[index]
        for k in range(3)
    ]
    acc = [m.acceleration_mps2 for m in samples]
    if samples and acc[0] is None:
        assert list(rec.acceleration_x) == []
    else:
        assert [
            list(rec.acceleration_x),
            list(rec.acceleration_y),
            list(rec.acceleration_z),
        ] == [[a[k] for a in acc] for k in range(3)]  # type: ignore[index]
    for v, m in zip(rec.valid, samples, strict=True):
        assert (bool(v & 1), bool(v & 2), bool(v & 4)) == m.gyro_valid
        if m.accel_valid is not None:
            assert (bool(v & 16), bool(v & 32), bool(v & 64)) == m.accel_valid
    assert list(rec.status) == [m.status for m in samples]
    assert list(rec.sequence) == [m.sequence for m in samples]
    assert list(rec.missed_before) == [m.missed_before for m in samples]
    assert list(rec.temperature_c) == [m.temperature_c for m in samples]
    if samples:
        assert rec.source == samples[0].source
        assert rec.delta == (samples[0].delta_angle_rad is not None)


def test_repository_capture_is_a_steady_turn(test_data: Path) -> None:
    # tests/data/kvh: 250 frames of our encoder (no KVH recording has a licence we may
    # copy), delta-angle radians at 1 kHz of a 0.5 rad/s turn about z, counter from 120.
    data = (test_data / "kvh" / "good.bin").read_bytes()
    assert len(data) == 250 * FRAME_BYTES
    dec = KvhDecoder(KvhConfig(output=KvhOutput.DELTA_ANGLE))
    samples = [m for m in dec.feed(data, STAMP) if isinstance(m, ImuSample)]
    assert len(samples) == 250
    assert [s.sequence for s in samples[:10]] == [120, 121, 122, 123, 124, 125, 126, 127, 0, 1]
    assert dec.missed_frames == 0
    step = struct.unpack(">f", struct.pack(">f", 0.0005))[0]  # as float32 carries it
    for s in samples:
        assert s.delta_angle_rad == (0.0, 0.0, step)
        assert s.acceleration_mps2 == (0.0, 0.0, 9.80665)
        assert s.gyro_valid == (True, True, True)
        assert s.accel_valid == (True, True, True)
        assert s.temperature_c == 25.0
    assert math.fsum(s.delta_angle_rad[2] for s in samples if s.delta_angle_rad) == (
        pytest.approx(0.125, rel=1e-6)
    )
