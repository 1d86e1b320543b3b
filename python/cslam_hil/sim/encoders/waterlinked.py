"""Water Linked DVL-A50 JSON velocity reports (TCP port 16171, one object per line).

Fields per the Water Linked JSON protocol (json_v3.1): ``time`` ms since the previous
report, ``vx, vy, vz`` m/s in the DVL frame (x forward, y right, z down: the vehicle's
velocity, unlike PD0 bottom track), ``fom``, ``covariance`` 3x3, ``altitude``,
``transducers`` (per-beam velocity, distance, rssi, nsd, beam_valid), ``velocity_valid``,
``status``, ``time_of_validity`` / ``time_of_transmission`` (Unix microseconds).
"""

from __future__ import annotations

from cslam_drivers.dvl.waterlinked import encode_waterlinked
from cslam_hil.sim.sensors import DvlReading

__all__ = ["encode_waterlinked_velocity"]


def encode_waterlinked_velocity(
    r: DvlReading, utc_ns: int, transmit_utc_ns: int, previous_utc_ns: int | None
) -> bytes:
    vx, vy, vz = r.velocity_mps  # forward, left, up
    valid = r.bottom_lock
    fom = 0.0025 if valid else 2.6
    sigma2 = fom * fom
    cov = [[sigma2, 0.0, 0.0], [0.0, sigma2, 0.0], [0.0, 0.0, sigma2]]
    transducers = [
        {
            "id": i,
            "velocity": 0.0,
            "distance": round(d, 3) if d > 0 else -1.0,
            "rssi": -35.0 if d > 0 else -95.0,
            "nsd": -90.0,
            "beam_valid": d > 0,
        }
        for i, d in enumerate(r.beam_range_m)
    ]
    doc = {
        "time": round((utc_ns - previous_utc_ns) / 1e6, 3) if previous_utc_ns else 0.0,
        "vx": round(vx, 5) if valid else 0.0,
        "vy": round(-vy, 5) if valid else 0.0,
        "vz": round(-vz, 5) if valid else 0.0,
        "fom": fom,
        "covariance": cov,
        "altitude": round(r.altitude_m, 3) if valid else -1.0,
        "transducers": transducers,
        "velocity_valid": valid,
        "status": 0,
        "format": "json_v3.1",
        "type": "velocity",
        "time_of_validity": (utc_ns + r.device_clock_offset_ns) // 1000,
        "time_of_transmission": (transmit_utc_ns + r.device_clock_offset_ns) // 1000,
    }
    return encode_waterlinked(doc)
