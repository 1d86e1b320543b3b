"""Inertial samples: fibre-optic gyros and IMUs (KVH DSP-1750/1760)."""

from __future__ import annotations

from dataclasses import dataclass

from cslam_hil.messages.base import Message


@dataclass(frozen=True, slots=True, kw_only=True)
class ImuSample(Message):
    """One gyro/IMU output frame in the sensor's own axes.

    The sensor is configured to output either angular rate or the angle integrated since the
    previous frame; exactly one of ``angular_rate_radps`` and ``delta_angle_rad`` is set.
    ``gyro_valid``/``accel_valid`` are the per-axis status bits. ``sequence`` is the device's
    wrapping frame counter and ``missed_before`` how many frames the counter says were lost
    just before this one (0 for the first frame seen). KVH's default output carries no
    time stamp, so ``device_ns`` is None and timing comes from the host stamps and sequence.
    """

    angular_rate_radps: tuple[float, float, float] | None = None
    delta_angle_rad: tuple[float, float, float] | None = None
    acceleration_mps2: tuple[float, float, float] | None = None
    gyro_valid: tuple[bool, bool, bool] = (True, True, True)
    accel_valid: tuple[bool, bool, bool] | None = None
    status: int = 0  # raw status byte
    sequence: int | None = None
    missed_before: int = 0
    temperature_c: float | None = None
    source: str = ""  # "KVH", ...
