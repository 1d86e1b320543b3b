"""PD6 ASCII and Water Linked JSON DVL output, on fixtures written from the protocol docs
(no public captures exist: see tests/data/pd6/SOURCE.md and tests/data/waterlinked/SOURCE.md)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cslam_drivers.dvl.pd6 import Pd6Decoder, parse_pd6_line
from cslam_drivers.dvl.waterlinked import (
    WaterLinkedDecoder,
    encode_waterlinked,
    parse_waterlinked,
)
from cslam_drivers.framing import ParseError
from cslam_hil.messages import (
    Attitude,
    DvlDeadReckoning,
    DvlFrame,
    DvlTracking,
    DvlVelocity,
    Message,
    Stamp,
)

DATA = Path(__file__).resolve().parents[1] / "data"
STAMP = Stamp(host_mono_ns=1, host_utc_ns=2)


def _bytewise(decoder: Pd6Decoder | WaterLinkedDecoder, data: bytes) -> list[Message]:
    out: list[Message] = []
    for i in range(len(data)):
        out += decoder.feed(data[i : i + 1], STAMP)
    return out + decoder.flush(STAMP)


def test_pd6_bursts_give_ship_frame_velocity_range_time_and_attitude() -> None:
    data = (DATA / "pd6" / "good.txt").read_bytes()
    dec = Pd6Decoder()
    out = dec.feed(data, STAMP) + dec.flush(STAMP)
    assert dec.stats.frames == 2
    assert dec.stats.errors == 0
    vel = [m for m in out if isinstance(m, DvlVelocity)]
    att = [m for m in out if isinstance(m, Attitude)]
    assert len(vel) == 2  # water track was invalid: only bottom track is reported
    first, second = vel
    assert first.frame is DvlFrame.SHIP
    assert first.tracking is DvlTracking.BOTTOM
    assert first.velocity_mps == (-0.011, 0.251, -0.003)  # vehicle velocity, as PD6 gives
    assert first.valid
    assert first.altitude_m == 12.10
    assert first.beam_ranges_m == (12.34, 12.5, 12.18, 12.41)
    assert first.temperature_c == 12.5
    assert first.speed_of_sound_mps == 1500.0
    assert first.device_ns == 1_715_689_815_500_000_000  # 2024-05-14 12:30:15.50 UTC
    assert not second.valid
    assert second.velocity_mps is None
    assert second.altitude_m is None  # range 0.00 = none
    assert att[0].yaw_rad == pytest.approx(math.radians(123.45))
    assert att[0].pitch_rad == pytest.approx(math.radians(-2.31))
    assert _bytewise(Pd6Decoder(), data) == out


def test_pd6_frame_preference_and_instrument_error_velocity() -> None:
    data = (DATA / "pd6" / "good.txt").read_bytes()
    dec = Pd6Decoder(prefer=(DvlFrame.INSTRUMENT,))
    v = next(m for m in dec.feed(data, STAMP) if isinstance(m, DvlVelocity))
    assert v.frame is DvlFrame.INSTRUMENT
    assert v.velocity_mps == (0.024, -0.006, -0.02)
    assert v.error_velocity_mps == -0.004
    with pytest.raises(ValueError, match="prefer"):
        Pd6Decoder(prefer=(DvlFrame.BEAM,))


def test_pd6_garbage_and_bad_lines_are_counted_and_skipped() -> None:
    data = (DATA / "pd6" / "good.txt").read_bytes()
    noisy = b"\x00\xffnoise" + data[:40] + b"\r\n:BI,+1,+2,A\r\n" + data
    dec = Pd6Decoder()
    out = dec.feed(noisy, STAMP) + dec.flush(STAMP)
    assert dec.stats.resyncs == 1
    assert dec.stats.errors >= 1
    clean = Pd6Decoder()
    expected = clean.feed(data, STAMP) + clean.flush(STAMP)
    assert out[-len(expected) :] == expected
    with pytest.raises(ParseError):
        parse_pd6_line(b":BS,+1,+2,+3,X")
    with pytest.raises(ParseError):
        parse_pd6_line(b":TS,2405141230155,35.0,+12.5,10.0,1500.0,0")


def test_waterlinked_reports() -> None:
    data = (DATA / "waterlinked" / "good.jsonl").read_bytes()
    dec = WaterLinkedDecoder()
    out = dec.feed(data, STAMP) + dec.flush(STAMP)
    assert dec.stats.frames == 4
    assert dec.ignored == 1  # the config response
    v, dr, invalid, water = out
    assert isinstance(v, DvlVelocity)
    assert v.frame is DvlFrame.FRD
    assert v.velocity_mps == (0.412, -0.021, 0.003)
    assert v.valid
    assert v.figure_of_merit_mps == 0.0021
    assert v.covariance_mps2 is not None
    assert v.covariance_mps2[0] == 2.1e-06
    assert v.covariance_mps2[1] == v.covariance_mps2[3]
    assert v.altitude_m == 3.42
    assert v.beam_ranges_m == (3.95, 3.88, 3.99, 3.91)
    assert v.device_ns == 1_715_689_815_123_456_000
    assert isinstance(dr, DvlDeadReckoning)
    assert dr.position_m == (12.31, -0.42, 1.05)
    assert dr.yaw_deg == 93.4
    assert isinstance(invalid, DvlVelocity)
    assert not invalid.valid
    assert invalid.velocity_mps is None
    assert invalid.altitude_m is None
    assert invalid.beam_ranges_m == (None, None, None, None)
    assert isinstance(water, DvlVelocity)
    assert water.tracking is DvlTracking.WATER
    assert _bytewise(WaterLinkedDecoder(), data) == out


@pytest.mark.parametrize(
    "line",
    [
        b'{"type": "velocity", "vx": 1}',
        b'{"type": "velocity", "vx": 1, "vy": 2, "vz": "x", "velocity_valid": true}',
        b'{"type": "velocity", "vx": 1, "vy": 2, "vz": 3, "velocity_valid": 1}',
        b"[1, 2]",
        b"{not json",
        b'{"vx": 1}',
    ],
)
def test_waterlinked_malformed_reports_raise_parse_error(line: bytes) -> None:
    with pytest.raises(ParseError):
        parse_waterlinked(line, STAMP)


@pytest.mark.parametrize("decoder", [Pd6Decoder, WaterLinkedDecoder])
def test_an_over_long_line_is_one_resync_however_it_is_chunked(
    decoder: type[Pd6Decoder] | type[WaterLinkedDecoder],
) -> None:
    # Found by bench/fuzz_parsers.py: a line longer than the limit, fed in pieces, was
    # counted as several resyncs.
    data = b"t" * 40_000 + b"\xa4"
    whole = decoder()
    assert whole.feed(data, STAMP) + whole.flush(STAMP) == []
    pieces = decoder()
    for i in range(0, len(data), 7_000):
        assert pieces.feed(data[i : i + 7_000], STAMP) == []
    assert pieces.flush(STAMP) == []
    assert pieces.stats == whole.stats
    assert whole.stats.resyncs == 1
    assert whole.stats.skipped_bytes == len(data)


def test_encoded_waterlinked_report_is_one_compact_line() -> None:
    report = {"type": "velocity", "vx": 0.5, "vy": -0.25, "vz": 0.0, "fom": 0.002,
              "altitude": 3.2, "velocity_valid": True, "status": 0,
              "time_of_validity": 1_700_000_000_000_000,
              "covariance": [[4e-6, 0, 0], [0, 4e-6, 0], [0, 0, 4e-6]],
              "transducers": []}  # fmt: skip
    line = encode_waterlinked(report)
    assert line.endswith(b"}\n")
    assert line.count(b"\n") == 1
    assert b" " not in line
    v = parse_waterlinked(line.rstrip(b"\n"), STAMP)
    assert isinstance(v, DvlVelocity)
    assert v.velocity_mps == (0.5, -0.25, 0.0)
    assert v.device_ns == 1_700_000_000_000_000_000
    with pytest.raises(ValueError, match="Out of range"):
        encode_waterlinked({**report, "vx": float("nan")})
