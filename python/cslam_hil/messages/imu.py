"""Inertial samples: fibre-optic gyros and IMUs (KVH DSP-1750/1760)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import reduce
from operator import add, and_

from cslam_hil.messages.base import Message

STANDARD_GRAVITY_MPS2 = 9.80665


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
    writes the columns as they are. Columns are sequences with a value per frame, in
    units an IMU gives them so that a decoder has nothing to convert per frame:

    - ``rotation``: the x, y and z columns, delta angles (rad) when ``delta``, else angular
      rates (rad/s);
    - ``acceleration_g``: the x, y and z columns in standard gravities (9.80665 m/s^2),
      None for a unit without accelerometers;
    - ``valid``: per-axis valid bits, 0-2 gyro x, y, z and 4-6 accelerometer x, y, z;
    - ``status``: the device's raw status; ``sequence``, ``missed_before``,
      ``temperature_c`` as in :class:`ImuSample`.
    """

    delta: bool
    rotation: tuple[Sequence[float], Sequence[float], Sequence[float]]
    acceleration_g: tuple[Sequence[float], Sequence[float], Sequence[float]] | None
    valid: Sequence[int]
    status: Sequence[int]
    sequence: Sequence[int]
    missed_before: Sequence[int]
    temperature_c: Sequence[float]
    source: str = ""

    def __len__(self) -> int:
        return len(self.valid)

    def acceleration_mps2(self, i: int) -> tuple[float, float, float] | None:
        """Frame ``i``'s acceleration in m/s^2 (None without accelerometers)."""
        acc = self.acceleration_g
        if acc is None:
            return None
        g = STANDARD_GRAVITY_MPS2
        return (acc[0][i] * g, acc[1][i] * g, acc[2][i] * g)

    def sample(self, i: int) -> ImuSample:
        """Frame ``i`` as its own message."""
        r = self.rotation
        rot = (r[0][i], r[1][i], r[2][i])
        v = self.valid[i]
        acc = self.acceleration_mps2(i)
        return ImuSample(
            host_mono_ns=self.host_mono_ns,
            host_utc_ns=self.host_utc_ns,
            device_ns=self.device_ns,
            sensor=self.sensor,
            angular_rate_radps=None if self.delta else rot,
            delta_angle_rad=rot if self.delta else None,
            acceleration_mps2=acc,
            gyro_valid=(bool(v & 1), bool(v & 2), bool(v & 4)),
            accel_valid=None if acc is None else (bool(v & 16), bool(v & 32), bool(v & 64)),
            status=self.status[i],
            sequence=self.sequence[i],
            missed_before=self.missed_before[i],
            temperature_c=self.temperature_c[i],
            source=self.source,
        )

    def samples(self) -> list[ImuSample]:
        return [self.sample(i) for i in range(len(self.valid))]

    def merged(self) -> ImuSample:
        """A delta-angle read as one sample (needs at least one frame): the delta angles
        summed in frame order (the rotation over the read), gyro valid only where every
        frame says so, ``missed_before`` the frames the sum stands for beyond one plus the
        lost ones, the rest from the last frame. A single frame is itself."""
        n = len(self.valid)
        if n == 0 or not self.delta:
            raise ValueError("only a read of delta angles (one frame or more) merges")
        if n == 1:
            return self.sample(0)
        r = self.rotation
        # Summed left to right from 0.0, as a loop would (sum() may compensate).
        delta = (reduce(add, r[0], 0.0), reduce(add, r[1], 0.0), reduce(add, r[2], 0.0))
        g = reduce(and_, self.valid, 7)
        v = self.valid[-1]
        acc = self.acceleration_mps2(n - 1)
        # Built here from the last frame's values (one object a read, not two via sample()).
        return ImuSample(
            host_mono_ns=self.host_mono_ns,
            host_utc_ns=self.host_utc_ns,
            device_ns=self.device_ns,
            sensor=self.sensor,
            delta_angle_rad=delta,
            acceleration_mps2=acc,
            gyro_valid=(bool(g & 1), bool(g & 2), bool(g & 4)),
            accel_valid=None if acc is None else (bool(v & 16), bool(v & 32), bool(v & 64)),
            status=self.status[-1],
            sequence=self.sequence[-1],
            missed_before=sum(self.missed_before) + n - 1,
            temperature_c=self.temperature_c[-1],
            source=self.source,
        )
