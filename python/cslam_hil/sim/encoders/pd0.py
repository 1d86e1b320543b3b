"""Teledyne RDI PD0 ensembles as an Explorer DVL sends them (bottom track only, no cells).

Ensemble = header (7F 7F, u16 byte count excluding the checksum, spare, number of data
types, u16 offsets) + fixed leader (58 B, ExplorerDVL firmware) + variable leader (60 B) +
bottom track (81 B) + u16 checksum (sum of all preceding bytes mod 65536). All little-endian.

Velocities are in ship coordinates (EX bits 4-3 = 10: starboard, forward, up, error), and,
as PD0 bottom track does, as the *bottom's* velocity relative to the instrument: the
negative of the vehicle's velocity. Bad values are -32768; no bottom detection is range 0.
"""

from __future__ import annotations

import struct
import time

from cslam_hil.sim.sensors import DvlReading

__all__ = ["PD0_BAD_VELOCITY", "encode_pd0"]

PD0_BAD_VELOCITY = -32768
FIXED_LEADER_SIZE = 58
VARIABLE_LEADER_SIZE = 60
BOTTOM_TRACK_SIZE = 81


def _fixed_leader() -> bytes:
    b = bytearray(FIXED_LEADER_SIZE)
    struct.pack_into("<H", b, 0, 0x0000)
    b[2], b[3] = 11, 5  # firmware 11.05 (ExplorerDVL family)
    b[4] = 0x4B  # 600 kHz (011), convex (bit 3), transducer attached (bit 6), down-facing
    b[5] = 0x42  # 30 degree beams (10), 4-beam janus
    b[6] = 0  # real data, not simulated by the instrument
    b[7] = 0  # lag length
    b[8] = 4  # beams
    b[9] = 0  # cells: bottom track only
    struct.pack_into("<HHH", b, 10, 1, 100, 88)  # pings/ensemble, cell length cm, blank cm
    b[16], b[17], b[18], b[19] = 1, 64, 5, 0
    struct.pack_into("<H", b, 20, 2000)  # error velocity max mm/s
    b[22], b[23], b[24] = 0, 0, 20  # time between pings 0:00.20
    b[25] = 0b00010111  # EX: ship coordinates, tilts used, 3-beam allowed, bin mapping
    struct.pack_into("<hh", b, 26, 0, 0)  # heading alignment, heading bias (0.01 deg)
    b[30], b[31] = 0x3D, 0x3D  # sensor source / available: sound speed, heading, pitch, roll
    struct.pack_into("<HHH", b, 32, 0, 0, 0x0501)  # bin-1 distance, pulse length, ref layer
    b[38] = 50  # false target threshold
    struct.pack_into("<H", b, 40, 0)  # transmit lag distance
    b[42:50] = b"\x07\x01\x02\x03\x04\x05\x06\x07"  # CPU board serial
    struct.pack_into("<H", b, 50, 0)  # bandwidth: wide
    b[52] = 255  # system power
    struct.pack_into("<I", b, 54, 20417)  # instrument serial number
    return bytes(b)


_FIXED = _fixed_leader()


def _variable_leader(r: DvlReading, device_utc_ns: int) -> bytes:
    b = bytearray(VARIABLE_LEADER_SIZE)
    struct.pack_into("<HH", b, 0, 0x0080, r.ensemble & 0xFFFF)
    sec, ns = divmod(device_utc_ns, 1_000_000_000)
    tm = time.gmtime(sec)
    b[4:11] = bytes(
        [
            tm.tm_year % 100,
            tm.tm_mon,
            tm.tm_mday,
            tm.tm_hour,
            tm.tm_min,
            tm.tm_sec,
            ns // 10_000_000,
        ]
    )
    b[11] = (r.ensemble >> 16) & 0xFF
    struct.pack_into("<H", b, 12, 0)  # BIT result: no errors
    struct.pack_into("<H", b, 14, round(r.sound_speed_mps))
    struct.pack_into("<H", b, 16, 4)  # transducer depth 0.4 m (dm)
    struct.pack_into("<H", b, 18, round(r.heading_deg * 100) % 36000)
    struct.pack_into("<hh", b, 20, 0, 0)  # pitch, roll (0.01 deg): a flat sea
    struct.pack_into("<H", b, 24, 35)  # salinity ppt
    struct.pack_into("<h", b, 26, round(r.temperature_c * 100))
    return bytes(b)


def _mm(v_mps: float) -> int:
    return max(-32767, min(32767, round(v_mps * 1000.0)))


def _bottom_track(r: DvlReading) -> bytes:
    b = bytearray(BOTTOM_TRACK_SIZE)
    struct.pack_into("<HHH", b, 0, 0x0600, 1, 0)
    b[6], b[7], b[8], b[9] = 220, 30, 0, 5
    struct.pack_into("<H", b, 10, 1000)
    ranges_cm = [max(0, min(0xFFFFFF, round(x * 100.0))) for x in r.beam_range_m]
    struct.pack_into("<4H", b, 16, *(c & 0xFFFF for c in ranges_cm))
    if r.bottom_lock:
        vx, vy, vz = r.velocity_mps  # vehicle over ground in the DVL frame: fwd, left, up
        # Ship frame (starboard, forward, up) of the bottom's motion = -(vehicle's motion).
        vel = [_mm(vy), _mm(-vx), _mm(-vz)]
        err = PD0_BAD_VELOCITY if r.three_beam else _mm(r.error_velocity_mps)
        vel.append(err)
        good = [0 if rc == 0 else 100 for rc in ranges_cm]
        corr = [0 if rc == 0 else 240 for rc in ranges_cm]
    else:
        vel = [PD0_BAD_VELOCITY] * 4
        good = [0, 0, 0, 0]
        corr = [0, 0, 0, 0]
    struct.pack_into("<4h", b, 24, *vel)
    b[32:36] = bytes(corr)
    b[36:40] = bytes(90 if c else 0 for c in corr)
    b[40:44] = bytes(good)
    struct.pack_into("<HHH", b, 44, 20, 40, 80)  # reference layer min/near/far, dm
    struct.pack_into("<4h", b, 50, *([PD0_BAD_VELOCITY] * 4))  # no water reference layer
    struct.pack_into("<H", b, 70, 800)  # max tracking depth dm
    b[72:76] = bytes(150 if c else 20 for c in corr)
    b[76] = 1
    b[77:81] = bytes((c >> 16) & 0xFF for c in ranges_cm)
    return bytes(b)


def encode_pd0(r: DvlReading, utc_ns: int) -> bytes:
    """One PD0 ensemble; ``utc_ns`` is the ping time, the RTC adds the device's offset."""
    n_types = 3
    header_size = 6 + 2 * n_types
    fl_off = header_size
    vl_off = fl_off + FIXED_LEADER_SIZE
    bt_off = vl_off + VARIABLE_LEADER_SIZE
    nbytes = bt_off + BOTTOM_TRACK_SIZE
    header = struct.pack("<BBHBB3H", 0x7F, 0x7F, nbytes, 0, n_types, fl_off, vl_off, bt_off)
    body = (
        header + _FIXED + _variable_leader(r, utc_ns + r.device_clock_offset_ns) + _bottom_track(r)
    )
    return body + struct.pack("<H", sum(body) & 0xFFFF)
