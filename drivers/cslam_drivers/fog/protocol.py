"""KVH DSP-1750/1760 (and 1775 format A) binary output, big-endian, 36-byte frames.

| off | size | field |
| 0   | 4    | header FE 81 FF 55 |
| 4   | 12   | X, Y, Z rotation, float32: rate or delta angle, rad or deg (configured) |
| 16  | 12   | X, Y, Z acceleration, float32, g (IMU models; reserved on the DSP-1760) |
| 28  | 1    | status: bits 0-2 gyro X/Y/Z valid, bits 4-6 accelerometer X/Y/Z valid |
| 29  | 1    | sequence counter 0..127 |
| 30  | 2    | temperature, int16 (whole degrees or hundredths, configured) |
| 32  | 4    | CRC-32/MPEG-2 over bytes 0..31 |

The output carries no time stamp: frames are timed by the host and the sequence counter,
whose gaps (mod 128) say how many frames were lost.
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

from cslam_drivers.framing import ParseError, Resyncing
from cslam_hil.messages import ImuBatch, ImuSample, Message, Stamp
from cslam_hil.messages.imu import STANDARD_GRAVITY_MPS2

__all__ = [
    "FRAME_BYTES",
    "HEADER",
    "AngleUnit",
    "KvhConfig",
    "KvhDecoder",
    "KvhOutput",
    "crc32_mpeg2",
    "encode_kvh",
    "parse_kvh",
]

HEADER = b"\xfe\x81\xff\x55"
FRAME_BYTES = 36

_BODY = struct.Struct(">6fBBh")
_CRC = struct.Struct(">I")
# Bulk decoding (KvhDecoder._bulk): a whole frame, and the CRC field as it reads once the
# frame's bytes are bit-reversed (then it is the reflected CRC, little-endian).
_FRAME = struct.Struct(">I6fBBhI")
_REFLECTED_CRC = struct.Struct("<32xI")
_HEADER_U32 = int.from_bytes(HEADER, "big")
_BULK_FRAMES = 64
_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def crc32_mpeg2(data: bytes) -> int:
    """CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, not reflected, no final XOR).

    zlib computes the reflected CRC-32 in C; reflecting every input byte and the result
    turns it into the non-reflected one, and the final XOR of zlib is undone.
    """
    r = zlib.crc32(data.translate(_REV8)) ^ 0xFFFFFFFF
    return int.from_bytes(r.to_bytes(4, "little").translate(_REV8), "big")


class KvhOutput(enum.Enum):
    """What the rotation fields hold, as configured on the unit (=ROTFMT)."""

    RATE = "rate"
    DELTA_ANGLE = "delta"


class AngleUnit(enum.Enum):
    RAD = "rad"
    DEG = "deg"


@dataclass(frozen=True, slots=True)
class KvhConfig:
    """How the unit is configured; the frames do not say it.

    ``output``: rate or delta angle. ``angle_unit``: radians or degrees (=ROTUNITS).
    ``accelerometers``: the model has them (1750/1775 IMU); on a DSP-1760 the bytes are
    reserved. ``temperature_hundredths``: temperature in 1/100 degree (else whole degrees).
    ``fahrenheit``: temperature reported in Fahrenheit.
    """

    output: KvhOutput = KvhOutput.DELTA_ANGLE
    angle_unit: AngleUnit = AngleUnit.RAD
    accelerometers: bool = True
    temperature_hundredths: bool = False
    fahrenheit: bool = False


def parse_kvh(frame: bytes, stamp: Stamp, config: KvhConfig = KvhConfig()) -> ImuSample:
    """Decode one 36-byte frame. Raises ParseError (header, length, CRC, status bits)."""
    if len(frame) != FRAME_BYTES:
        raise ParseError("frame is not 36 bytes")
    if frame[:4] != HEADER:
        raise ParseError("bad header")
    if crc32_mpeg2(frame[:32]) != _CRC.unpack_from(frame, 32)[0]:
        raise ParseError("CRC mismatch")
    return _decode(frame, stamp, config, 0)


def _decode(frame: bytes, stamp: Stamp, config: KvhConfig, missed: int) -> ImuSample:
    return _sample(_values(frame), stamp, config, missed)


_Values = tuple[float, float, float, float, float, float, int, int, int]


def _values(frame: bytes) -> _Values:
    """The checked body fields of a frame whose header and CRC held (ParseError if bad)."""
    v: _Values = _BODY.unpack_from(frame, 4)
    if v[6] & 0x88:
        raise ParseError("status bits 3/7 set")
    if v[7] > 127:
        raise ParseError("sequence counter out of range")
    # float32 values summed in double cannot overflow: the sum is finite iff all six are.
    if not math.isfinite(v[0] + v[1] + v[2] + v[3] + v[4] + v[5]):
        raise ParseError("non-finite value")
    return v


def _temperature_c(temp: int, config: KvhConfig) -> float:
    t = temp / 100.0 if config.temperature_hundredths else float(temp)
    if config.fahrenheit:
        t = (t - 32.0) * 5.0 / 9.0
    return t


def _acceleration(
    v: _Values, config: KvhConfig
) -> tuple[tuple[float, float, float] | None, tuple[bool, bool, bool] | None]:
    """A frame's acceleration (m/s^2) and its valid bits, or (None, None) without
    accelerometers."""
    if not config.accelerometers:
        return None, None
    g = STANDARD_GRAVITY_MPS2
    status = v[6]
    return (v[3] * g, v[4] * g, v[5] * g), (
        bool(status & 0x10),
        bool(status & 0x20),
        bool(status & 0x40),
    )


def _sample(v: _Values, stamp: Stamp, config: KvhConfig, missed: int) -> ImuSample:
    gx, gy, gz, _, _, _, status, seq, temp = v
    scale = math.pi / 180.0 if config.angle_unit is AngleUnit.DEG else 1.0
    rot = (gx * scale, gy * scale, gz * scale)
    t = _temperature_c(temp, config)
    accel, accel_valid = _acceleration(v, config)
    return ImuSample(
        host_mono_ns=stamp.host_mono_ns,
        host_utc_ns=stamp.host_utc_ns,
        angular_rate_radps=rot if config.output is KvhOutput.RATE else None,
        delta_angle_rad=rot if config.output is KvhOutput.DELTA_ANGLE else None,
        acceleration_mps2=accel,
        gyro_valid=(bool(status & 0x01), bool(status & 0x02), bool(status & 0x04)),
        accel_valid=accel_valid,
        status=status,
        sequence=seq,
        missed_before=missed,
        temperature_c=t,
        source="KVH",
    )


def _batch(values: list[_Values], missed: list[int], stamp: Stamp, config: KvhConfig) -> ImuBatch:
    """The good frames of one chunk as one columnar message: what ``_sample`` gives for each
    frame (the same floats), column by column. The columns are the frames transposed, in
    the unit's own units where the message takes them (g, the status byte as valid bits):
    at a thousand frames a second, per-frame work is what counts."""
    gx: Sequence[float]
    gy: Sequence[float]
    gz: Sequence[float]
    if values:
        gx, gy, gz, ax, ay, az, status, seq, temp = zip(*values, strict=True)
    else:
        gx = gy = gz = ax = ay = az = status = seq = temp = ()
    if config.angle_unit is AngleUnit.DEG:
        scale = math.pi / 180.0
        gx, gy, gz = ([v * scale for v in c] for c in (gx, gy, gz))
    if config.temperature_hundredths or config.fahrenheit:
        temperature = [_temperature_c(t, config) for t in temp]
    else:
        temperature = list(map(float, temp))
    return ImuBatch(
        host_mono_ns=stamp.host_mono_ns,
        host_utc_ns=stamp.host_utc_ns,
        delta=config.output is KvhOutput.DELTA_ANGLE,
        rotation=(gx, gy, gz),
        acceleration_g=(ax, ay, az) if config.accelerometers else None,
        valid=status,  # bits 0-2 gyro, 4-6 accelerometer valid: the layout ImuBatch takes
        status=status,
        sequence=seq,
        missed_before=missed,
        temperature_c=temperature,
        source="KVH",
    )


def encode_kvh(
    rotation: tuple[float, float, float],
    acceleration_g: tuple[float, float, float],
    status: int,
    sequence: int,
    temperature: int,
) -> bytes:
    """One frame in the unit's own units (what it would send): for simulators and tests."""
    body = HEADER + _BODY.pack(*rotation, *acceleration_g, status, sequence, temperature)
    return body + _CRC.pack(crc32_mpeg2(body))


class KvhDecoder(Resyncing):
    """KVH binary stream decoder: header search, CRC check, sequence-gap counting.

    The header FE 81 FF 55 can occur inside a frame's floats, so a candidate is accepted only
    when its CRC holds; a candidate failing its CRC is an error only if the bytes are at a
    frame boundary (right after a good frame), else a resync. ``missed_frames`` totals the
    gaps the sequence counter shows.
    """

    def __init__(self, config: KvhConfig = KvhConfig(), *, bulk: bool = True) -> None:
        """``bulk``: accept runs of whole, good frames in one pass (the same decisions as
        the per-frame loop, which ``bulk=False`` runs alone: the reference it is tested
        against)."""
        super().__init__()
        self.config = config
        self.bulk = bulk
        self.missed_frames = 0
        self._last_seq: int | None = None
        self._buf = bytearray()
        self._aligned = False  # the buffer starts where a good frame ended

    def _skip(self, n: int) -> None:
        if n > 0:
            super()._skip(n)
            self._aligned = False

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        values, missed = self._scan(data)
        return [_sample(v, stamp, self.config, m) for v, m in zip(values, missed, strict=True)]

    def feed_batch(self, data: bytes, stamp: Stamp) -> ImuBatch:
        """``feed`` as one columnar message, without an object per frame: same state, stats
        and counting."""
        values, missed = self._scan(data)
        return _batch(values, missed, stamp, self.config)

    def _scan(self, data: bytes) -> tuple[list[_Values], list[int]]:
        st = self.stats
        st.bytes_in += len(data)
        buf = self._buf
        buf += data
        values: list[_Values] = []
        missed_out: list[int] = []
        pos, n = 0, len(buf)
        bulk = self.bulk
        while True:
            if bulk and n - pos >= FRAME_BYTES and buf.startswith(HEADER, pos):
                pos = self._bulk(buf, pos, n, values, missed_out)
            start = buf.find(HEADER, pos)
            if start < 0:
                keep = max(pos, n - 3)  # a header may be split across chunks
                self._skip(keep - pos)
                pos = keep
                break
            self._skip(start - pos)
            pos = start
            if n - pos < FRAME_BYTES:
                break
            frame = bytes(buf[pos : pos + FRAME_BYTES])
            if crc32_mpeg2(frame[:32]) != _CRC.unpack_from(frame, 32)[0]:
                if self._aligned:
                    st.count_error("CRC mismatch")
                self._aligned = False
                self._skip(1)
                pos += 1
                continue
            seq = frame[29]
            missed = 0
            if self._last_seq is not None and seq <= 127:
                missed = (seq - self._last_seq - 1) % 128
            try:
                v = _values(frame)
            except ParseError as e:
                st.count_error(str(e))
                self._skip(FRAME_BYTES)
                pos += FRAME_BYTES
                continue
            self._last_seq = seq
            self.missed_frames += missed
            self._garbage = False
            self._aligned = True
            st.frames += 1
            values.append(v)
            missed_out.append(missed)
            pos += FRAME_BYTES
        del buf[:pos]
        return values, missed_out

    def _bulk(
        self, buf: bytearray, pos: int, n: int, values: list[_Values], missed_out: list[int]
    ) -> int:
        """The run of good frames at ``pos`` (header, CRC and fields all pass), taken the way
        the per-frame loop takes them one by one (a good frame right where the previous
        one ended skips nothing); returns where the run ends. The loop then deals with what
        stopped it (a bad CRC, a bad field, a partial frame) exactly as before.

        One pass per chunk instead of one per frame: the chunk is bit-reversed once so
        that zlib's reflected CRC-32 checks each frame (see crc32_mpeg2), and the frames
        and their CRCs are unpacked by two ``iter_unpack``.
        """
        crc32 = zlib.crc32
        isfinite = math.isfinite
        last = self._last_seq
        good = missed_sum = 0
        while n - pos >= FRAME_BYTES:
            # Blocks of at most _BULK_FRAMES: a candidate header that fails costs one
            # block's copy, not the rest of a long buffer's.
            end = pos + min((n - pos) // FRAME_BYTES, _BULK_FRAMES) * FRAME_BYTES
            raw = bytes(buf[pos:end])
            rev = raw.translate(_REV8)
            off = 0
            for f, (crc_rev,) in zip(
                _FRAME.iter_unpack(raw), _REFLECTED_CRC.iter_unpack(rev), strict=True
            ):
                if (
                    f[0] != _HEADER_U32
                    or crc32(rev[off : off + 32]) ^ 0xFFFFFFFF != crc_rev
                    or f[7] & 0x88
                    or f[8] > 127
                    or not isfinite(f[1] + f[2] + f[3] + f[4] + f[5] + f[6])
                ):
                    break
                seq = f[8]
                missed = 0 if last is None else (seq - last - 1) % 128
                last = seq
                missed_sum += missed
                values.append(f[1:10])
                missed_out.append(missed)
                good += 1
                off += FRAME_BYTES
            pos += off
            if pos < end:
                break
        if good:
            self._last_seq = last
            self.missed_frames += missed_sum
            self._garbage = False
            self._aligned = True
            self.stats.frames += good
        return pos

    def flush(self, stamp: Stamp) -> list[Message]:
        if self._buf:
            self._skip(len(self._buf))
            self._buf.clear()
        return []
