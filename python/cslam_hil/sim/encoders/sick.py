"""SICK CoLa-B ``sSN LMDscandata`` telegrams (LMS1xx), as streamed after ``sEN LMDscandata 1``.

One 16-bit channel ``DIST1`` of millimetre ranges (0 = no echo) with the reading's counters,
times and frequencies; the telegram layout and its framing are the driver's
(:func:`cslam_drivers.laser.sick.encode_scandata`, :func:`~cslam_drivers.laser.sick.encode_cola_b`).
"""

from __future__ import annotations

import numpy as np

from cslam_drivers.laser.sick import ScanTelegram, encode_cola_b, encode_scandata
from cslam_hil.sim.sensors import LaserReading

__all__ = ["encode_cola_b_scan"]


def encode_cola_b_scan(r: LaserReading, serial_number: int = 1_234_567) -> bytes:
    ranges_mm = np.clip(np.rint(r.ranges_m * 1000.0), 0, 65535).astype(np.uint16)
    # Measurement frequency (units of 100 Hz): beams per second over the full revolution.
    meas_freq = round(r.scan_frequency_hz * 360.0 / r.step_deg / 100.0)
    telegram = ScanTelegram(
        version=1,
        device_number=1,
        serial_number=serial_number,
        device_status=(0, 0),  # OK
        telegram_counter=r.telegram_counter,
        scan_counter=r.scan_counter,
        time_since_start_us=r.time_since_startup_us,
        time_of_transmission_us=r.transmission_time_us,
        scan_frequency_hz=r.scan_frequency_hz,
        measurement_frequency_hz=meas_freq * 100.0,
        channels=("DIST1",),
    )
    payload = encode_scandata(
        telegram, round(r.start_angle_deg * 10000), round(r.step_deg * 10000), ranges_mm
    )
    return encode_cola_b(payload)
