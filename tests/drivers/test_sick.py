"""SICK LMDscandata on real LMS111, LMS511 and TiM781S captures (CoLa-B), and the same scans
re-encoded as CoLa-A telegrams."""

from __future__ import annotations

import itertools
import math
import random
import struct
from pathlib import Path

import numpy as np
import pytest
from frames import cola_a_from_cola_b

from cslam_drivers.framing import ParseError
from cslam_drivers.laser.sick import (
    ColaADecoder,
    ColaBDecoder,
    ScanTelegram,
    encode_cola_b,
    encode_scandata,
    parse_cola_a,
    parse_cola_b,
    sick_capture_payloads,
)
from cslam_hil.messages import LaserScan, Message, Stamp

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

STAMP = Stamp(host_mono_ns=5, host_utc_ns=6)

# name, scans, points, start angle (deg, SICK convention), step (deg), scan rate (Hz)
CAPTURES = [
    ("20210302_lms111.pcapng.json", 175, 541, -45.0, 0.5, 50.0),
    ("20210301_lms511.pcapng.json", 136, 1141, -5.0, 1 / 6, 25.0),
    ("20210125-tim781s-scandata.pcapng.json", 140, 811, -45.0, 1 / 3, 15.0),
]


def _decode(decoder: ColaBDecoder | ColaADecoder, chunks: list[bytes]) -> list[LaserScan]:
    out: list[Message] = []
    for c in chunks:
        out += decoder.feed(c, STAMP)
    out += decoder.flush(STAMP)
    assert all(isinstance(m, LaserScan) for m in out)
    return out  # type: ignore[return-value]


def _raw_dist1(telegram: bytes) -> list[int]:
    """DIST1 values read straight from the bytes (an independent reading of the layout)."""
    i = telegram.index(b"DIST1") + 5 + 4 + 4 + 4 + 2
    (n,) = struct.unpack_from(">H", telegram, i)
    return list(struct.unpack_from(f">{n}H", telegram, i + 2))


@pytest.mark.parametrize(("name", "scans", "points", "start_deg", "step_deg", "hz"), CAPTURES)
def test_cola_b_captures_point_counts_angles_and_ranges(
    shared_data: Path,
    name: str,
    scans: int,
    points: int,
    start_deg: float,
    step_deg: float,
    hz: float,
) -> None:
    payloads = [p for _, p in sick_capture_payloads(shared_data / "sick_cola" / name)]
    out, telegrams = _assert_scans(payloads, scans, points, start_deg, step_deg, hz)
    # A static indoor scene: consecutive scans agree to a few centimetres (median).
    diffs = [np.nanmedian(np.abs(a.ranges_m - b.ranges_m)) for a, b in itertools.pairwise(out)]
    assert max(diffs) < 0.03
    # Scan counters advance by one per scan; where one repeats, the capture holds the same
    # telegram twice (a TCP retransmission), byte for byte.
    for i in range(1, len(out)):
        step = (out[i].scan_counter or 0) - (out[i - 1].scan_counter or 0)
        assert step == 1 or (step == 0 and telegrams[i] == telegrams[i - 1])


def test_repository_captures_hold_three_lms111_scans(test_data: Path) -> None:
    # tests/data/cola-b: the first three scans of the LMS111 capture as the scanner sent
    # them; tests/data/cola-a: the same scans as CoLa-A telegrams.
    data = (test_data / "cola-b" / "good.bin").read_bytes()
    scans, telegrams = _assert_scans([data], 3, *CAPTURES[0][2:])
    # The scan counter, read at its offset (telegram counter, then scan counter).
    head = len(b"sSN LMDscandata ")
    assert [s.scan_counter for s in scans] == [
        struct.unpack_from(">H", t, 8 + head + 12)[0] for t in telegrams
    ]
    ascii_dec = ColaADecoder()
    assert _decode(ascii_dec, [(test_data / "cola-a" / "good.txt").read_bytes()]) == scans
    assert ascii_dec.stats.errors == 0


def _assert_scans(
    payloads: list[bytes], scans: int, points: int, start_deg: float, step_deg: float, hz: float
) -> tuple[list[LaserScan], list[bytes]]:
    """Decode a CoLa-B stream; check each scan against its telegram's own fields. Returns
    the scans and their telegrams."""
    dec = ColaBDecoder()
    out = _decode(dec, payloads)
    assert len(out) == scans
    assert dec.stats.errors == 0
    assert dec.stats.resyncs == 0
    telegrams = []
    for p in payloads:
        pos = 0
        while p[pos : pos + 4] == b"\x02\x02\x02\x02":
            n = int.from_bytes(p[pos + 4 : pos + 8], "big") + 9
            if p[pos + 8 : pos + 23] == b"sSN LMDscandata":
                telegrams.append(p[pos : pos + n])
            pos += n
    assert len(telegrams) == scans
    for scan, telegram in zip(out, telegrams, strict=True):
        assert scan.ranges_m.shape == (points,)
        assert math.degrees(scan.angle_start_rad) == pytest.approx(start_deg - 90.0)
        assert math.degrees(scan.angle_increment_rad) == pytest.approx(step_deg, abs=1e-4)
        raw = np.array(_raw_dist1(telegram))
        expected = np.where(raw == 0, np.nan, raw / 1000.0)
        np.testing.assert_allclose(scan.ranges_m, expected, rtol=1e-6)
        assert scan.scan_period_ns == round(1e9 / hz)
    return out, telegrams


def test_cola_a_gives_the_same_scans_as_cola_b(shared_data: Path) -> None:
    for name, *_ in CAPTURES:
        payloads = [p for _, p in sick_capture_payloads(shared_data / "sick_cola" / name)]
        telegrams = [p for p in payloads if p[8:23] == b"sSN LMDscandata"][:20]
        ascii_stream = b"".join(cola_a_from_cola_b(t) for t in telegrams)
        binary = _decode(ColaBDecoder(), telegrams)
        rng = random.Random(name)
        chunks = []
        pos = 0
        while pos < len(ascii_stream):
            step = rng.randint(1, 3000)
            chunks.append(ascii_stream[pos : pos + step])
            pos += step
        ascii_scans = _decode(ColaADecoder(), chunks)
        assert len(ascii_scans) == len(binary) == 20
        for a, b in zip(ascii_scans, binary, strict=True):
            assert a.device_ns == b.device_ns
            assert a.ranges_m.tobytes() == b.ranges_m.tobytes()
            assert a.angle_start_rad == b.angle_start_rad
            assert a.angle_increment_rad == b.angle_increment_rad
            assert a.scan_counter == b.scan_counter
            assert a.sensor_time_us == b.sensor_time_us
            if b.intensities is not None:
                assert a.intensities is not None
                assert a.intensities.tobytes() == b.intensities.tobytes()


# Hand-written after the LMS1xx telegram listing: 50 Hz, DIST1 with 5 points from -45 degrees
# in 0.5 degree steps, no RSSI, no optional blocks.
DOCUMENTATION_TELEGRAM = (
    b"\x02sRA LMDscandata 1 1 89A27F 0 0 343 347 27477BA9 2747813B 0 0 7 0 0 1388 168 0 1 "
    b"DIST1 3F800000 00000000 FFF92230 1388 5 0 3E8 7D0 FA0 1F4 0 0 0 0 0 0\x03"
)


def test_lms1xx_documentation_style_cola_a_telegram() -> None:
    scan = parse_cola_a(DOCUMENTATION_TELEGRAM, STAMP)
    assert scan is not None
    np.testing.assert_allclose(scan.ranges_m, [np.nan, 1.0, 2.0, 4.0, 0.5])
    assert math.degrees(scan.angle_start_rad) == pytest.approx(-135.0)
    assert math.degrees(scan.angle_increment_rad) == pytest.approx(0.5)
    assert scan.scan_counter == 0x347
    assert scan.scan_period_ns == 20_000_000


def test_bad_checksum_is_counted_and_the_next_telegram_found(shared_data: Path) -> None:
    payloads = [p for _, p in sick_capture_payloads(shared_data / "sick_cola" / CAPTURES[0][0])]
    telegrams = [p for p in payloads if p[8:23] == b"sSN LMDscandata"][:3]
    broken = bytearray(telegrams[1])
    broken[100] ^= 0x01
    dec = ColaBDecoder()
    out = _decode(dec, [telegrams[0], b"\x00\x02\x02", bytes(broken), telegrams[2]])
    assert len(out) == 2
    assert dec.stats.errors == 1
    with pytest.raises(ParseError, match="checksum"):
        parse_cola_b(bytes(broken), STAMP)
    assert parse_cola_b(telegrams[0], STAMP) == out[0]


def test_cola_a_huge_hex_value_is_a_parse_error() -> None:
    # Found by bench/fuzz_parsers.py: a channel value of more hex digits than int64 holds.
    text = (
        "sSN LMDscandata 1 1 89A27F 0 0 343 347 27477BA9 2747813B 0 0 7 0 0 1388 168 0 1 "
        "DIST1 3F800000 00000000 FFF92230 1388 2 3E8 " + "F" * 40 + " 0 0 0 0 0 0"
    )
    with pytest.raises(ParseError, match="out of range"):
        parse_cola_a(b"\x02" + text.encode() + b"\x03", STAMP)
    dec = ColaADecoder()
    assert dec.feed(b"\x02" + text.encode() + b"\x03", STAMP) == []
    assert dec.stats.errors == 1


def _telegram(**changes: object) -> ScanTelegram:
    fields: dict[str, object] = {
        "version": 1,
        "device_number": 1,
        "serial_number": 0x89A27F,
        "device_status": (0, 0),
        "telegram_counter": 0x343,
        "scan_counter": 0x347,
        "time_since_start_us": 0x27477BA9,
        "time_of_transmission_us": 0x2747813B,
        "scan_frequency_hz": 50.0,
        "measurement_frequency_hz": 36_000.0,
        "channels": ("DIST1",),
    }
    fields.update(changes)
    return ScanTelegram(**fields)  # type: ignore[arg-type]


def test_encoded_scan_is_the_documentation_telegram_in_binary() -> None:
    # The same scan as test_lms1xx_documentation_style_cola_a_telegram, as CoLa-B.
    payload = encode_scandata(_telegram(), -450_000, 5000, [0, 1000, 2000, 4000, 500])
    telegram = encode_cola_b(payload)
    assert telegram[:8] == b"\x02\x02\x02\x02" + len(payload).to_bytes(4, "big")
    scan = parse_cola_b(telegram, STAMP)
    assert scan is not None
    assert scan == parse_cola_a(DOCUMENTATION_TELEGRAM, STAMP)
    assert scan.time_increment_ns == round(1e9 / 36_000)
    assert scan.sensor_time_us == 0x27477BA9
    assert ColaBDecoder().feed(b"\x00" + telegram + telegram[:5], STAMP) == [scan]


def test_scan_encoders_refuse_what_the_telegram_cannot_hold() -> None:
    with pytest.raises(ValueError, match="u16"):
        encode_scandata(_telegram(), 0, 5000, [70_000])
    with pytest.raises(ValueError, match="one row"):
        encode_scandata(_telegram(), 0, 5000, [[1, 2]])
    with pytest.raises(ValueError, match="payload"):
        encode_cola_b(b"")
