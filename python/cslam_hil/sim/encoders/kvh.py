"""KVH DSP-1760 standard binary frames, as the unit sends them configured for rate output in
radians (the 1760 has no accelerometers: those 12 bytes are zero). The frame layout and its
CRC are the driver's (:func:`cslam_drivers.fog.protocol.encode_kvh`).
"""

from __future__ import annotations

from cslam_drivers.fog import protocol as kvh
from cslam_hil.sim.sensors import FogReading

__all__ = ["encode_kvh"]

_NO_ACCELEROMETERS = (0.0, 0.0, 0.0)


def encode_kvh(r: FogReading) -> bytes:
    """One frame: gyro X/Y/Z valid bits set when the reading is valid; whole degrees C."""
    status = 0x07 if r.valid else 0x00
    return kvh.encode_kvh(
        r.rate_radps, _NO_ACCELEROMETERS, status, r.sequence & 0x7F, r.temperature_c
    )
