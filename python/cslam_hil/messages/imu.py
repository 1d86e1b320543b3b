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


@dataclass(frozen=True, slots=True, kw_only=True)
class ImuBatch(Message):
    """The frames of one read of a high-rate gyro/IMU (a 1 kHz FOG), column by column.

    The same content as the :class:`ImuSample` of each frame (all stamped with the read's
    arrival) without an object per frame: a decoder that can give a read this way
    (``feed_batch``) saves the boat's core a thousand objects a second, and the recording
    writes the columns as they are. ``delta``: ``rotation`` holds delta angles (rad), else
    angular rates (rad/s). ``gyro_valid``/``accel_valid`` are per-axis bit masks (1 x,
    2 y, 4 z); ``acceleration_mps2``/``accel_valid`` are None for a unit without
    accelerometers. The lists are not to be modified.
    """

    delta: bool
    rotation: list[tuple[float, float, float]]
    acceleration_mps2: list[tuple[float, float, float]] | None
    gyro_valid: list[int]
    accel_valid: list[int] | None
    status: list[int]
    sequence: list[int]
    missed_before: list[int]
    temperature_c: list[float]
    source: str = ""

    def __len__(self) -> int:
        return len(self.rotation)

    def sample(self, i: int) -> ImuSample:
        """Frame ``i`` as its own message."""
        rot = self.rotation[i]
        g = self.gyro_valid[i]
        acc = self.acceleration_mps2
        av = self.accel_valid
        a = None if av is None else av[i]
        return ImuSample(
            host_mono_ns=self.host_mono_ns,
            host_utc_ns=self.host_utc_ns,
            device_ns=self.device_ns,
            sensor=self.sensor,
            angular_rate_radps=None if self.delta else rot,
            delta_angle_rad=rot if self.delta else None,
            acceleration_mps2=None if acc is None else acc[i],
            gyro_valid=(bool(g & 1), bool(g & 2), bool(g & 4)),
            accel_valid=None if a is None else (bool(a & 1), bool(a & 2), bool(a & 4)),
            status=self.status[i],
            sequence=self.sequence[i],
            missed_before=self.missed_before[i],
            temperature_c=self.temperature_c[i],
            source=self.source,
        )

    def samples(self) -> list[ImuSample]:
        return [self.sample(i) for i in range(len(self.rotation))]

    def merged(self) -> ImuSample:
        """The read as one sample (needs at least one frame): the rotations summed in frame
        order (delta angles add up over the read; for rates the sum is not used and the
        last frame's rate stands), gyro valid only where every frame says so,
        ``missed_before`` the frames the sum stands for beyond one plus the lost ones, the
        rest from the last frame. A single frame is itself."""
        n = len(self.rotation)
        if n == 0:
            raise ValueError("no frames to merge")
        last = self.sample(n - 1)
        if n == 1:
            return last
        dx = dy = dz = 0.0
        for r in self.rotation:
            dx += r[0]
            dy += r[1]
            dz += r[2]
        g = 7
        for v in self.gyro_valid:
            g &= v
        return ImuSample(
            host_mono_ns=last.host_mono_ns,
            host_utc_ns=last.host_utc_ns,
            device_ns=last.device_ns,
            sensor=last.sensor,
            angular_rate_radps=last.angular_rate_radps,
            delta_angle_rad=(dx, dy, dz) if self.delta else None,
            acceleration_mps2=last.acceleration_mps2,
            gyro_valid=(bool(g & 1), bool(g & 2), bool(g & 4)),
            accel_valid=last.accel_valid,
            status=last.status,
            sequence=last.sequence,
            missed_before=sum(self.missed_before) + n - 1,
            temperature_c=last.temperature_c,
            source=self.source,
        )
