"""SICK CoLa-B ``sSN LMDscandata`` telegrams (LMS1xx), as streamed after ``sEN LMDscandata 1``.

Frame: STX STX STX STX (02 02 02 02), u32 big-endian payload length, payload, one checksum
byte = XOR of the payload. Payload = ``sSN LMDscandata `` then big-endian binary fields in
the order of docs/protocols.md (SICK LMDscandata): version, device number, serial, device
status, telegram and scan counters, time since start-up and of transmission (microseconds),
digital I/O, the reserved word, scan and measurement frequencies, encoders (none), one
16-bit channel ``DIST1`` (scale 1.0, offset 0, start angle and step in 1/10000 deg,
millimetre ranges, 0 = no echo), no 8-bit channels, and the position, name, comment, time
and event flags.
"""

from __future__ import annotations

import struct

import numpy as np

from cslam_hil.sim.sensors import LaserReading

__all__ = ["encode_cola_b_scan", "frame_cola_b"]

STX4 = b"\x02\x02\x02\x02"


def frame_cola_b(payload: bytes) -> bytes:
    x = 0
    for byte in payload:
        x ^= byte
    return STX4 + struct.pack(">I", len(payload)) + payload + bytes([x])


def encode_cola_b_scan(r: LaserReading, serial_number: int = 1_234_567) -> bytes:
    ranges_mm = np.clip(np.rint(r.ranges_m * 1000.0), 0, 65535).astype(">u2")
    n = int(ranges_mm.shape[0])
    scan_freq = round(r.scan_frequency_hz * 100)
    # Measurement frequency (units of 100 Hz): beams per second over the full revolution.
    meas_freq = round(r.scan_frequency_hz * 360.0 / r.step_deg / 100.0)
    head = b"sSN LMDscandata " + struct.pack(
        ">HHIBBHHIIBBBBHIIHH",
        1,  # version
        1,  # device number
        serial_number,
        0,
        0,  # device status: OK
        r.telegram_counter & 0xFFFF,
        r.scan_counter & 0xFFFF,
        r.time_since_startup_us & 0xFFFFFFFF,
        r.transmission_time_us & 0xFFFFFFFF,
        0,
        0,  # digital inputs
        0,
        0,  # digital outputs
        0,  # reserved
        scan_freq,
        meas_freq,
        0,  # encoders
        1,  # 16-bit channels
    )
    channel = (
        b"DIST1"
        + struct.pack(
            ">ffiHH",
            1.0,
            0.0,
            round(r.start_angle_deg * 10000),
            round(r.step_deg * 10000),
            n,
        )
        + ranges_mm.tobytes()
    )
    tail = struct.pack(">HHHHHH", 0, 0, 0, 0, 0, 0)  # 8-bit channels, position, name,
    # comment, time and event flags: none present
    return frame_cola_b(head + channel + tail)
