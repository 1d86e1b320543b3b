"""Wire encoders against the byte layouts of docs/protocols.md, checked field by field.

These checks decode with struct by hand (independently of the encoders' own code), so a
wrong offset, sign or scale shows up as a value mismatch.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from cslam_drivers.fog.protocol import crc32_mpeg2
from cslam_drivers.gps.protocol import nmea_checksum
from cslam_hil.sim.encoders import (
    encode_cola_b_scan,
    encode_gps_epoch,
    encode_hdt,
    encode_kvh,
    encode_pd0,
    encode_rot,
)
from cslam_hil.sim.sensors import DvlReading, FogReading, GpsReading, HeadingReading, LaserReading


def _gps(fix: bool = True) -> GpsReading:
    return GpsReading(
        t_ns=0,
        emit_ns=0,
        fix=fix,
        lat_deg=39.5610 + 1.0 / 60.0 * 0.5,  # 39 deg 34.16 min
        lon_deg=-(2.6290),
        alt_m=51.1,
        quality=2,
        satellites=11,
        hdop=0.95,
        sigma_east_m=0.6,
        sigma_north_m=0.8,
        sigma_alt_m=1.6,
        speed_mps=1.852 / 3.6,  # 1 knot
        course_deg=123.4,
        east_m=0.0,
        north_m=0.0,
    )


UTC_NS = 1_781_514_000 * 10**9 + 1_250_000_000  # 2026-06-15 09:00:01.25


def test_nmea_checksum_of_a_known_sentence() -> None:
    # gpsd's NMEA documentation example sentence and its checksum.
    body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    assert nmea_checksum(body.encode()) == 0x47


def test_gps_epoch_fields_and_checksums() -> None:
    lines = encode_gps_epoch(_gps(), UTC_NS).split(b"\r\n")
    assert lines[-1] == b""
    gst, gga, rmc = (ln.decode() for ln in lines[:3])
    for s in (gga, rmc, gst):
        body, hh = s[1:].split("*")
        assert int(hh, 16) == nmea_checksum(body.encode())
        assert len(s) + 2 <= 82
    f = gga.split("*")[0].split(",")
    assert f[0] == "$GPGGA"
    assert f[1] == "090001.25"
    assert f[2] == "3934.16000"
    assert f[3] == "N"
    assert f[4] == "00237.74000"
    assert f[5] == "W"
    assert f[6] == "2"
    assert f[7] == "11"
    assert f[8] == "0.95"
    assert float(f[9]) + float(f[11]) == pytest.approx(51.1, abs=0.01)
    r = rmc.split("*")[0].split(",")
    assert r[2] == "A"
    assert r[9] == "150626"
    assert float(r[7]) == pytest.approx(1.0, abs=1e-3)
    assert float(r[8]) == pytest.approx(123.4)
    g = gst.split("*")[0].split(",")
    assert float(g[6]) == pytest.approx(0.8)
    assert float(g[7]) == pytest.approx(0.6)


def test_gps_outage_sends_empty_fields() -> None:
    gst, gga, rmc = encode_gps_epoch(_gps(fix=False), UTC_NS).decode().split("\r\n")[:3]
    assert gga.split(",")[2] == ""
    assert gga.split(",")[6] == "0"
    assert rmc.split(",")[2] == "V"
    assert gst.split(",")[2] == ""


def test_heading_sentences() -> None:
    r = HeadingReading(t_ns=0, emit_ns=0, heading_true_deg=271.5, rate_of_turn_deg_per_min=-12.0)
    assert encode_hdt(r).startswith(b"$HEHDT,271.50,T*")
    rot = encode_rot(r).decode()
    body, hh = rot[1:].strip().split("*")
    assert body == "HEROT,-12.0,A"
    assert int(hh, 16) == nmea_checksum(body.encode())


def test_crc32_mpeg2_check_value() -> None:
    assert crc32_mpeg2(b"123456789") == 0x0376E6E7


def test_kvh_frame_layout() -> None:
    r = FogReading(
        t_ns=0,
        emit_ns=0,
        rate_radps=(0.001, -0.002, 0.25),
        sequence=127,
        valid=True,
        temperature_c=36,
    )
    b = encode_kvh(r)
    assert len(b) == 36
    assert b[:4] == bytes.fromhex("fe81ff55")
    x, y, z = struct.unpack(">fff", b[4:16])
    assert (x, y, z) == pytest.approx((0.001, -0.002, 0.25), rel=1e-6)
    assert b[28] == 0x07
    assert b[29] == 127
    assert struct.unpack(">h", b[30:32])[0] == 36
    assert struct.unpack(">I", b[32:36])[0] == crc32_mpeg2(b[:32])


def _dvl(lock: bool = True, three: bool = False) -> DvlReading:
    return DvlReading(
        t_ns=0,
        emit_ns=0,
        ensemble=70001,
        bottom_lock=lock,
        three_beam=three,
        velocity_mps=(1.234, -0.056, 0.002),
        error_velocity_mps=0.003,
        beam_range_m=(10.5, 10.6, 0.0 if three else 10.4, 10.55) if lock else (0, 0, 0, 0),
        altitude_m=9.1,
        heading_deg=12.34,
        temperature_c=17.5,
        sound_speed_mps=1515.0,
        device_clock_offset_ns=0,
    )


def test_pd0_ensemble_layout_and_bottom_track_signs() -> None:
    b = encode_pd0(_dvl(), UTC_NS)
    assert b[:2] == b"\x7f\x7f"
    nbytes, n_types = struct.unpack_from("<H", b, 2)[0], b[5]
    assert len(b) == nbytes + 2
    assert struct.unpack_from("<H", b, nbytes)[0] == sum(b[:nbytes]) & 0xFFFF
    offsets = struct.unpack_from(f"<{n_types}H", b, 6)
    ids = [struct.unpack_from("<H", b, o)[0] for o in offsets]
    assert ids == [0x0000, 0x0080, 0x0600]
    fl, vl, bt = offsets
    assert (b[fl + 25] >> 3) & 0x03 == 2  # ship coordinates
    assert b[fl + 4] & 0x07 == 3  # 600 kHz
    ens = struct.unpack_from("<H", b, vl + 2)[0] + 65536 * b[vl + 11]
    assert ens == 70001
    assert tuple(b[vl + 4 : vl + 11]) == (26, 6, 15, 9, 0, 1, 25)
    assert struct.unpack_from("<H", b, vl + 18)[0] == 1234
    vel = struct.unpack_from("<4h", b, bt + 24)
    # bottom relative to the DVL, ship axes (stbd, fwd, up) = -(vehicle): vehicle moves
    # forward 1.234 and left 0.056 -> bottom moves aft 1.234 and to starboard 0.056.
    assert vel[:3] == (-56, -1234, -2)
    ranges = struct.unpack_from("<4H", b, bt + 16)
    assert ranges == (1050, 1060, 1040, 1055)


def test_pd0_lost_lock_and_three_beam() -> None:
    b = encode_pd0(_dvl(lock=False), UTC_NS)
    bt = struct.unpack_from("<3H", b, 6)[2]
    assert struct.unpack_from("<4h", b, bt + 24) == (-32768,) * 4
    assert struct.unpack_from("<4H", b, bt + 16) == (0, 0, 0, 0)
    b3 = encode_pd0(_dvl(three=True), UTC_NS)
    bt3 = struct.unpack_from("<3H", b3, 6)[2]
    v3 = struct.unpack_from("<4h", b3, bt3 + 24)
    assert v3[3] == -32768
    assert v3[1] == -1234
    assert struct.unpack_from("<4H", b3, bt3 + 16)[2] == 0


def test_cola_b_lmdscandata_layout() -> None:
    ranges = np.array([0.0, 1.0, 2.5, 19.999, 0.0123])
    r = LaserReading(
        t_ns=0,
        emit_ns=0,
        ranges_m=ranges,
        start_angle_deg=-45.0,
        step_deg=0.5,
        scan_counter=10,
        telegram_counter=2,
        time_since_startup_us=123456789,
        transmission_time_us=123471789,
        scan_frequency_hz=25.0,
    )
    b = encode_cola_b_scan(r)
    assert b[:4] == b"\x02\x02\x02\x02"
    n = struct.unpack(">I", b[4:8])[0]
    payload = b[8 : 8 + n]
    assert len(b) == 8 + n + 1
    x = 0
    for byte in payload:
        x ^= byte
    assert b[-1] == x
    assert payload.startswith(b"sSN LMDscandata ")
    p = payload[len(b"sSN LMDscandata ") :]
    version, _dev, _serial = struct.unpack_from(">HHI", p, 0)
    assert version == 1
    tele, scan, t_up, t_tx = struct.unpack_from(">HHII", p, 10)
    assert (tele, scan, t_up, t_tx) == (2, 10, 123456789, 123471789)
    scan_freq, _meas_freq, n_enc, n16 = struct.unpack_from(">IIHH", p, 28)
    assert scan_freq == 2500
    assert n_enc == 0
    assert n16 == 1
    assert p[40:45] == b"DIST1"
    scale, offset, start, step, count = struct.unpack_from(">ffiHH", p, 45)
    assert (scale, offset, start, step, count) == (1.0, 0.0, -450000, 5000, 5)
    data = struct.unpack_from(">5H", p, 61)
    assert data == (0, 1000, 2500, 19999, 12)
    assert len(p) == 61 + 10 + 12  # six trailing u16 flags/counts


def test_all_encoders_round_numbers_in_range() -> None:
    # Extreme but legal values must not overflow any field.
    r = FogReading(
        t_ns=0,
        emit_ns=0,
        rate_radps=(math.pi, -math.pi, 10.0),
        sequence=300,
        valid=False,
        temperature_c=-5,
    )
    b = encode_kvh(r)
    assert b[28] == 0
    assert b[29] == 300 % 128
