"""NMEA sentences decoded to hand-computed values: units, signs, empty fields, context."""

from __future__ import annotations

import math

import pytest
from frames import nmea

from cslam_drivers.framing import ParseError
from cslam_drivers.gps.protocol import (
    NmeaContext,
    NmeaDecoder,
    encode_nmea,
    nmea_checksum,
    parse_nmea,
    split_nmea,
)
from cslam_hil.messages import (
    Attitude,
    FaaMode,
    FixMode,
    FixQuality,
    GpsDop,
    GpsFix,
    GpsVelocity,
    Heading,
    HeadingReference,
    Message,
    Stamp,
    YawRate,
)

STAMP = Stamp(host_mono_ns=1, host_utc_ns=2)
KNOT = 1852.0 / 3600.0
DAY_NS = 86_400 * 10**9


def one(body: str, ctx: NmeaContext | None = None) -> Message:
    msgs = parse_nmea(nmea(body), STAMP, ctx)
    assert len(msgs) == 1
    return msgs[0]


def test_gga_values_and_signs() -> None:
    m = one("GNGGA,123519.25,4807.038,S,01131.000,W,4,08,0.9,545.4,M,-46.9,M,1.2,0031")
    assert isinstance(m, GpsFix)
    assert m.lat_deg == pytest.approx(-(48 + 7.038 / 60))
    assert m.lon_deg == pytest.approx(-(11 + 31.0 / 60))
    assert (m.quality, m.mode, m.num_satellites, m.hdop) == (
        FixQuality.RTK_FIXED,
        FixMode.FIX_3D,
        8,
        0.9,
    )
    assert (m.alt_msl_m, m.geoid_separation_m, m.dgps_age_s, m.dgps_station) == (
        545.4,
        -46.9,
        1.2,
        31,
    )
    assert m.time_of_day_ns == ((12 * 60 + 35) * 60 + 19) * 10**9 + 250_000_000
    assert m.device_ns is None  # no date known yet
    assert (m.talker, m.sentence) == ("GN", "GGA")


def test_empty_fields_are_none_not_zero() -> None:
    m = one("GPGGA,,,,,,0,,,,M,,M,,")
    assert isinstance(m, GpsFix)
    assert (m.lat_deg, m.lon_deg, m.alt_msl_m, m.hdop, m.time_of_day_ns) == (None,) * 5
    assert m.mode is FixMode.NO_FIX
    assert not m.valid
    h = one("GPHDT,,T")
    assert isinstance(h, Heading)
    assert h.heading_rad is None
    assert not h.valid


def test_rmc_speed_date_variation_and_faa_override() -> None:
    m = one("GPRMC,225446,A,4916.45,N,12311.12,W,000.5,054.7,191194,020.3,E,A")
    assert isinstance(m, GpsFix)
    assert m.speed_mps == pytest.approx(0.5 * KNOT)
    assert m.track_true_deg == 54.7
    assert m.magnetic_variation_deg == 20.3
    assert m.device_ns == 785_285_686 * 10**9  # 1994-11-19 22:54:46 UTC
    assert m.mode is FixMode.FIX_2D
    bad = one("GPRMC,225446,A,4916.45,N,12311.12,W,000.5,054.7,191194,020.3,W,N")
    assert isinstance(bad, GpsFix)
    assert bad.magnetic_variation_deg == -20.3
    assert bad.faa_mode is FaaMode.NOT_VALID
    assert not bad.valid


def test_vtg_both_layouts() -> None:
    new = one("GPVTG,054.7,T,034.4,M,005.5,N,010.2,K,A")
    old = one("GPVTG,054.7,034.4,005.5,010.2")
    for m in (new, old):
        assert isinstance(m, GpsVelocity)
        assert m.track_true_deg == 54.7
        assert m.track_magnetic_deg == 34.4
        assert m.speed_mps == pytest.approx(5.5 * KNOT)
    kmh_only = one("GPVTG,,T,,M,,N,36.0,K,A")
    assert isinstance(kmh_only, GpsVelocity)
    assert kmh_only.speed_mps == pytest.approx(10.0)


def test_heading_rate_of_turn_and_attitude_conventions() -> None:
    h = one("HEHDT,274.07,T")
    assert isinstance(h, Heading)
    assert h.heading_rad == pytest.approx(math.radians(274.07))
    assert h.reference is HeadingReference.TRUE
    assert h.yaw_enu_rad == pytest.approx(math.radians(90 - 274.07 + 360))
    mag = one("APHDM,93.0,M")
    assert isinstance(mag, Heading)
    assert mag.reference is HeadingReference.MAGNETIC
    # ROT: degrees per minute, bow to starboard positive -> counter-clockwise rad/s.
    r = one("HEROT,-3.4,A")
    assert isinstance(r, YawRate)
    assert r.yaw_rate_radps == pytest.approx(math.radians(3.4) / 60)
    assert r.valid
    invalid = one("HEROT,12.0,V")
    assert isinstance(invalid, YawRate)
    assert not invalid.valid
    heading, att = parse_nmea(
        nmea("PASHR,123519.00,090.50,T,+1.25,-2.50,+0.10,0.020,0.030,0.040,1,1"), STAMP
    )
    assert isinstance(heading, Heading)
    assert isinstance(att, Attitude)
    assert heading.heading_rad == pytest.approx(math.radians(90.5))
    assert (att.roll_rad, att.pitch_rad) == pytest.approx((math.radians(1.25), math.radians(-2.5)))
    assert att.heave_m == pytest.approx(-0.1)
    assert att.yaw_std_rad == pytest.approx(math.radians(0.04))
    assert parse_nmea(nmea("PASHR,POS,0,03,183530.00,2037.76012,N"), STAMP) == []


def test_gsa_and_gst_feed_the_fix_of_the_same_epoch() -> None:
    dec = NmeaDecoder()
    out = dec.feed(
        nmea("GPZDA,150119.00,09,03,2022,00,00")
        + nmea("GPGST,150119.000,004.0,008.7,004.7,132.3,006.8,007.2,00014")
        + nmea("GPGSA,A,2,02,10,28,,,,,,,,,,02.2,02.2,01.0")
        + nmea("GPGGA,150119.000,2037.76012,N,08704.07373,W,1,03,2.2,72.35,M,-13.9,M,,")
        + nmea("GPRMC,150119.000,A,2037.7601,N,08704.0737,W,0.0,359.4,090322,,,A"),
        STAMP,
    )
    dop = next(m for m in out if isinstance(m, GpsDop))
    assert (dop.mode, dop.satellites_used, dop.pdop, dop.vdop) == (
        FixMode.FIX_2D,
        (2, 10, 28),
        2.2,
        1.0,
    )
    gga, rmc = (m for m in out if isinstance(m, GpsFix))
    assert (gga.std_north_m, gga.std_east_m, gga.std_up_m) == (6.8, 7.2, 14.0)
    assert gga.mode is FixMode.FIX_2D  # what the GSA of this epoch said
    assert rmc.mode is FixMode.FIX_2D
    assert gga.device_ns == rmc.device_ns == 1_646_838_079 * 10**9  # 2022-03-09 15:01:19


def test_date_moves_on_at_midnight() -> None:
    dec = NmeaDecoder()
    out = dec.feed(
        nmea("GPRMC,235959.00,A,4916.45,N,12311.12,W,0.0,0.0,311224,,,A")
        + nmea("GPGGA,000000.00,4916.45,N,12311.12,W,1,08,0.9,10.0,M,0.0,M,,"),
        STAMP,
    )
    rmc, gga = out
    assert isinstance(rmc, GpsFix)
    assert isinstance(gga, GpsFix)
    assert gga.device_ns is not None
    assert rmc.device_ns is not None
    assert gga.device_ns - rmc.device_ns == 10**9  # 2025-01-01 00:00:00, one second later
    assert dec.context.date is not None
    assert dec.context.date.isoformat() == "2025-01-01"


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (nmea("GPHDT,274.07,T")[:-4] + b"00\r\n", "checksum mismatch"),
        (b"$GPHDT,274.07,T", "missing checksum"),
        (b"$GPHDT,274.07,T*0G", "malformed checksum"),
        (b"GPHDT,274.07,T*19", "not an NMEA sentence"),
        (b"$GPHDT,274.07,T" + b"0" * 130 + b"*00", "sentence too long"),
    ],
)
def test_framing_rejections(line: bytes, reason: str) -> None:
    with pytest.raises(ParseError, match=reason):
        split_nmea(line)


def test_lower_case_checksum_and_any_talker() -> None:
    line = nmea("XXHDT,90.0,T")  # checksum 0x1B
    assert line.endswith(b"*1B\r\n")
    (m,) = parse_nmea(line[:-4] + b"1b\r\n", STAMP)  # a-f accepted in lower case
    assert isinstance(m, Heading)
    assert m.talker == "XX"  # dispatch on the type whatever the talker
    with pytest.raises(ParseError, match="bad coordinate"):
        parse_nmea(nmea("GPGGA,123519,48x7.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"), STAMP)


def test_decoder_counts_and_restarts_on_dollar() -> None:
    good = nmea("HEHDT,10.0,T")
    dec = NmeaDecoder()
    out = dec.feed(b"$GPGGA,12351" + good + b"junk\r\n" + good[:-3] + b"*00\r\n" + good, STAMP)
    assert len(out) == 2
    assert dec.stats.frames == 2
    assert dec.stats.errors == 1  # the bad checksum
    assert dec.stats.resyncs == 2  # the cut GGA, the junk line
    assert dec.stats.error_kinds == {"checksum mismatch": 1}
    assert dec.flush(STAMP) == []


def test_encode_nmea_frames_what_split_nmea_reads() -> None:
    line = encode_nmea("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
    # gpsd's documentation example, checksum 47.
    assert line == b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
    assert split_nmea(line).fields[1] == "4807.038"
    ais = encode_nmea("AIVDM,1,1,,A,13aEOK?P00PD2wVMdLDRhgvL289?,0", start="!")
    assert split_nmea(ais).kind == "VDM"
    assert encode_nmea("HEHDT,1.0,T")[-5:] == b"*%02X\r\n" % nmea_checksum(b"HEHDT,1.0,T")


@pytest.mark.parametrize(
    ("body", "start"),
    [
        ("GPHDT,1*2,T", "$"),
        ("GP$HDT,1,T", "$"),
        ("GPHDT,\t1,T", "$"),
        ("GPHDT,°,T", "$"),
        ("GPTXT," + "x" * 130, "$"),
        ("GPHDT,1,T", "#"),
    ],
)
def test_encode_nmea_refuses_what_is_no_sentence(body: str, start: str) -> None:
    with pytest.raises(ValueError, match="NMEA"):
        encode_nmea(body, start=start)
