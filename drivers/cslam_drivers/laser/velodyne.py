"""Velodyne VLP-16 and HDL-32E data packets (UDP port 2368, 1206-byte payload, little-endian).

A packet is 12 blocks of 100 bytes (``FF EE``, azimuth u16 in 0.01 degree, 32 x (distance
u16 in 2 mm, reflectivity u8)), a u32 time stamp (microseconds past the hour), the return
mode byte (0x37 strongest, 0x38 last, 0x39 dual) and the product byte (0x22 VLP-16, 0x21
HDL-32E). A VLP-16 block holds two firing sequences of 16 lasers, an HDL-32E block one of 32.
Each laser's azimuth is interpolated between blocks by its firing time.

Points are in the sensor frame x forward, y left, z up (Velodyne's manual uses y forward, x
right, azimuth clockwise from y; converted here). ``ring`` orders lasers by elevation.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cslam_drivers.framing import DecoderStats, ParseError
from cslam_hil.messages import LaserScan, Message, PointCloud, Stamp
from cslam_hil.messages._arrays import frozen_array

__all__ = [
    "DATA_PORT",
    "PACKET_BYTES",
    "POSITION_PORT",
    "VelodyneDecoder",
    "VelodyneModel",
    "horizontal_scan",
    "parse_velodyne",
]

DATA_PORT = 2368
POSITION_PORT = 8308
PACKET_BYTES = 1206
POSITION_BYTES = 512
_BLOCK = 100
_DUAL = 0x39
_RETURN_MODES = (0x37, 0x38, 0x39)


@dataclass(frozen=True)
class VelodyneModel:
    """Geometry and timing of one sensor model."""

    name: str
    elevations_deg: tuple[float, ...]  # by laser id
    firings_per_block: int
    laser_spacing_us: float  # between consecutive lasers of a firing
    firing_period_us: float  # between firing sequences

    @property
    def lasers(self) -> int:
        return len(self.elevations_deg)


VLP16 = VelodyneModel(
    name="VLP-16",
    elevations_deg=(-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15),
    firings_per_block=2,
    laser_spacing_us=2.304,
    firing_period_us=55.296,
)
# HDL-32E manual: lasers 0..31 alternate between the lower and upper halves of the fan.
HDL32E = VelodyneModel(
    name="HDL-32E",
    elevations_deg=(
        -30.67,
        -9.33,
        -29.33,
        -8.00,
        -28.00,
        -6.67,
        -26.67,
        -5.33,
        -25.33,
        -4.00,
        -24.00,
        -2.67,
        -22.67,
        -1.33,
        -21.33,
        0.00,
        -20.00,
        1.33,
        -18.67,
        2.67,
        -17.33,
        4.00,
        -16.00,
        5.33,
        -14.67,
        6.67,
        -13.33,
        8.00,
        -12.00,
        9.33,
        -10.67,
        10.67,
    ),
    firings_per_block=1,
    laser_spacing_us=1.152,
    firing_period_us=46.08,
)
MODELS = {0x22: VLP16, 0x21: HDL32E}
_PRODUCT_OF = {m.name: pid for pid, m in MODELS.items()}


@dataclass(frozen=True)
class _Tables:
    """Per-model constants laid out as (block, channel) arrays for vectorized decoding."""

    laser: np.ndarray[Any, Any]  # laser id of each of the 32 channel slots
    fraction: np.ndarray[Any, Any]  # firing time within the block / block duration
    time_us: np.ndarray[Any, Any]  # firing time within the block
    cos_elev: np.ndarray[Any, Any]
    sin_elev: np.ndarray[Any, Any]
    ring: np.ndarray[Any, Any]
    block_us: float


def _tables(model: VelodyneModel) -> _Tables:
    slots = np.arange(32)
    laser = slots % model.lasers
    firing = slots // model.lasers
    t = firing * model.firing_period_us + laser * model.laser_spacing_us
    block_us = model.firing_period_us * model.firings_per_block
    elev = np.radians(np.asarray(model.elevations_deg, dtype=np.float64))[laser]
    order = np.argsort(np.asarray(model.elevations_deg), kind="stable")
    ring_of_laser = np.empty(model.lasers, dtype=np.uint8)
    ring_of_laser[order] = np.arange(model.lasers, dtype=np.uint8)
    return _Tables(
        laser=laser,
        fraction=t / block_us,
        time_us=t,
        cos_elev=np.cos(elev),
        sin_elev=np.sin(elev),
        ring=ring_of_laser[laser],
        block_us=block_us,
    )


_TABLES = {pid: _tables(m) for pid, m in MODELS.items()}
_DTYPE = np.dtype([("flag", "<u2"), ("azimuth", "<u2"), ("ch", [("d", "<u2"), ("r", "u1")], 32)])


def _check(packet: bytes | memoryview) -> tuple[int, int]:
    if len(packet) != PACKET_BYTES:
        raise ParseError("data packet is not 1206 bytes")
    for b in range(12):
        if packet[b * _BLOCK] != 0xFF or packet[b * _BLOCK + 1] != 0xEE:
            raise ParseError("block flag is not FF EE")
    mode, product = packet[1204], packet[1205]
    if product not in MODELS:
        raise ParseError(f"unsupported product id 0x{product:02x}")
    if mode not in _RETURN_MODES:
        raise ParseError(f"unknown return mode 0x{mode:02x}")
    return mode, product


def parse_velodyne(packet: bytes, stamp: Stamp, model: str | None = None) -> PointCloud:
    """Decode one 1206-byte data packet into its points. Raises ParseError.

    ``model`` ("VLP-16", "HDL-32E") overrides the packet's product byte, which some units
    get wrong (a VLP-16 capture reporting 0x21 is known; its 1327 µs packet period is the
    VLP-16's 12 x 110.592 µs, not the HDL-32E's 12 x 46.08 µs)."""
    mode, product = _check(packet)
    if model is not None:
        product = _PRODUCT_OF[model]
    blocks = np.frombuffer(packet, _DTYPE, 12)
    az_raw = blocks["azimuth"].astype(np.int64)
    if az_raw.max() >= 36000:
        raise ParseError("azimuth out of range")
    tab = _TABLES[product]
    dual = mode == _DUAL
    # Azimuth advance over one block: from the next firing block (dual mode: blocks come in
    # pairs with one azimuth), the last one repeating the previous advance.
    step = 2 if dual else 1
    firing_az = az_raw[::step]
    gaps = np.diff(firing_az) % 36000
    gaps = np.append(gaps, gaps[-1] if gaps.size else 0)
    gap = np.repeat(gaps, step)[:12]
    az = (az_raw[:, None] + gap[:, None] * tab.fraction[None, :]) % 36000  # 0.01 deg
    dist_m = blocks["ch"]["d"].astype(np.float64) * 0.002
    refl = blocks["ch"]["r"]
    block_index = np.arange(12) // step
    t_us = block_index[:, None] * tab.block_us + tab.time_us[None, :]
    keep = dist_m > 0
    alpha = np.radians(az[keep] / 100.0)  # clockwise from forward
    r = dist_m[keep]
    ce = np.broadcast_to(tab.cos_elev, dist_m.shape)[keep]
    se = np.broadcast_to(tab.sin_elev, dist_m.shape)[keep]
    xy = r * ce
    azimuth = np.remainder(-alpha + math.pi, 2 * math.pi) - math.pi
    ring = np.broadcast_to(tab.ring, dist_m.shape)[keep]
    return PointCloud(
        host_mono_ns=stamp.host_mono_ns,
        host_utc_ns=stamp.host_utc_ns,
        x_m=frozen_array(xy * np.cos(alpha), np.float32),
        y_m=frozen_array(-xy * np.sin(alpha), np.float32),
        z_m=frozen_array(r * se, np.float32),
        intensity=frozen_array(refl[keep], np.uint8),
        ring=frozen_array(ring, np.uint8),
        azimuth_rad=frozen_array(azimuth, np.float32),
        time_offset_ns=frozen_array(np.round(t_us[keep] * 1000.0), np.int64),
        sensor_time_us=int.from_bytes(packet[1200:1204], "little"),
        model=MODELS[product].name,
        source="velodyne",
    )


def _concat(clouds: list[PointCloud]) -> PointCloud:
    first = clouds[0]
    base = first.sensor_time_us or 0

    def cat(name: str) -> np.ndarray[Any, Any]:
        out = np.concatenate([getattr(c, name) for c in clouds])
        out.setflags(write=False)
        return out

    # Time offsets become relative to the first packet (wrapping at the hour).
    offsets = [
        c.time_offset_ns + (((c.sensor_time_us or 0) - base) % 3_600_000_000) * 1000 for c in clouds
    ]
    t = np.concatenate(offsets)
    t.setflags(write=False)
    last = clouds[-1]
    return PointCloud(
        host_mono_ns=last.host_mono_ns,
        host_utc_ns=last.host_utc_ns,
        x_m=cat("x_m"),
        y_m=cat("y_m"),
        z_m=cat("z_m"),
        intensity=cat("intensity"),
        ring=cat("ring"),
        azimuth_rad=cat("azimuth_rad"),
        time_offset_ns=t,
        sensor_time_us=first.sensor_time_us,
        model=first.model,
        source=first.source,
    )


def _select(cloud: PointCloud, mask: np.ndarray[Any, Any]) -> PointCloud:
    def pick(a: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
        out: np.ndarray[Any, Any] = a[mask]
        out.setflags(write=False)
        return out

    return PointCloud(
        host_mono_ns=cloud.host_mono_ns,
        host_utc_ns=cloud.host_utc_ns,
        x_m=pick(cloud.x_m),
        y_m=pick(cloud.y_m),
        z_m=pick(cloud.z_m),
        intensity=pick(cloud.intensity),
        ring=pick(cloud.ring),
        azimuth_rad=pick(cloud.azimuth_rad),
        time_offset_ns=pick(cloud.time_offset_ns),
        sensor_time_us=cloud.sensor_time_us,
        model=cloud.model,
        source=cloud.source,
    )


def horizontal_scan(
    cloud: PointCloud,
    *,
    ring: int | None = None,
    angle_increment_rad: float = math.radians(0.2),
) -> LaserScan:
    """A planar scan from one laser ring: the nearest horizontal range per azimuth bin over
    [-π, π), NaN where the ring saw nothing. ``ring`` defaults to the ring closest to the
    horizontal plane (VLP-16: -1 degree; HDL-32E: 0 degrees)."""
    if angle_increment_rad <= 0:
        raise ValueError("angle_increment_rad must be positive")
    model = VLP16 if cloud.model == VLP16.name else HDL32E
    if ring is None:
        elev = sorted(model.elevations_deg)
        ring = min(range(len(elev)), key=lambda i: (abs(elev[i]), elev[i]))
    if not 0 <= ring < model.lasers:
        raise ValueError(f"ring must be in [0, {model.lasers})")
    n = round(2 * math.pi / angle_increment_rad)
    ranges = np.full(n, np.inf, dtype=np.float64)
    sel = cloud.ring == ring
    x = cloud.x_m[sel].astype(np.float64)
    y = cloud.y_m[sel].astype(np.float64)
    horiz = np.hypot(x, y)
    bins = np.floor((np.arctan2(y, x) + math.pi) / (2 * math.pi) * n).astype(np.int64) % n
    np.minimum.at(ranges, bins, horiz)
    ranges[np.isinf(ranges)] = np.nan
    return LaserScan(
        host_mono_ns=cloud.host_mono_ns,
        host_utc_ns=cloud.host_utc_ns,
        device_ns=cloud.device_ns,
        ranges_m=frozen_array(ranges, np.float32),
        angle_start_rad=-math.pi,
        angle_increment_rad=2 * math.pi / n,
        range_max_m=100.0 if model is VLP16 else 70.0,
        sensor_time_us=cloud.sensor_time_us,
        source="velodyne",
    )


class VelodyneDecoder:
    """Velodyne data-packet stream decoder.

    The stream is the UDP payloads in order. A data packet is recognized by its 12 block
    flags at 100-byte strides, its return-mode and product bytes; bytes between packets are
    skipped (position packets, 512 bytes each, are counted in ``position_packets`` rather
    than as resyncs). ``per_revolution`` joins packets into one cloud per turn (emitted when
    the azimuth wraps); ``slice_scan`` also emits :func:`horizontal_scan` of each cloud.
    """

    def __init__(
        self,
        *,
        per_revolution: bool = False,
        slice_scan: bool = False,
        model: str | None = None,
    ) -> None:
        if model is not None and model not in _PRODUCT_OF:
            raise ValueError(f"model must be one of {sorted(_PRODUCT_OF)} or None")
        self.stats = DecoderStats()
        self._model = model
        self.position_packets = 0
        self._per_rev = per_revolution
        self._slice = slice_scan
        self._buf = bytearray()
        self._run = 0  # length of the current run of skipped bytes
        self._pending: list[PointCloud] = []
        self._last_az: int | None = None

    def _end_run(self) -> None:
        if self._run:
            if self._run % POSITION_BYTES == 0:
                self.position_packets += self._run // POSITION_BYTES
            else:
                self.stats.resyncs += 1
            self.stats.skipped_bytes += self._run
            self._run = 0

    def _emit(self, cloud: PointCloud, out: list[Message]) -> None:
        out.append(cloud)
        if self._slice:
            out.append(horizontal_scan(cloud))

    def _packet(self, packet: bytes, stamp: Stamp, out: list[Message]) -> None:
        try:
            cloud = parse_velodyne(packet, stamp, self._model)
        except ParseError as e:
            self.stats.count_error(str(e))
            return
        self.stats.frames += 1
        if not self._per_rev:
            self._emit(cloud, out)
            return
        az = [packet[b * _BLOCK + 2] | (packet[b * _BLOCK + 3] << 8) for b in range(12)]
        wrapped_before = self._last_az is not None and az[0] < self._last_az
        wrap_inside = any(b < a for a, b in itertools.pairwise(az))
        self._last_az = az[-1]
        if wrapped_before and self._pending:
            self._emit(_concat(self._pending), out)  # the turn ended between packets
            self._pending = []
        if wrap_inside:
            # The turn ends inside this packet: points before the wrap (clockwise azimuth
            # at or past the packet's first) close it, the rest open the next one.
            alpha_deg = np.degrees(-cloud.azimuth_rad.astype(np.float64)) % 360.0
            before = alpha_deg >= az[0] / 100.0 - 0.5
            self._pending.append(_select(cloud, before))
            self._emit(_concat(self._pending), out)
            self._pending = [_select(cloud, ~before)]
        else:
            self._pending.append(cloud)

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        self.stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[Message] = []
        pos, n = 0, len(buf)
        while True:
            start = buf.find(b"\xff\xee", pos)
            if start < 0:
                keep = max(pos, n - 1)
                self._run += keep - pos
                pos = keep
                break
            self._run += start - pos
            pos = start
            if n - pos < PACKET_BYTES:
                break
            if (
                all(
                    buf[pos + b * _BLOCK] == 0xFF and buf[pos + b * _BLOCK + 1] == 0xEE
                    for b in range(12)
                )
                and buf[pos + 1205] in MODELS
                and buf[pos + 1204] in _RETURN_MODES
            ):
                self._end_run()
                self._packet(bytes(buf[pos : pos + PACKET_BYTES]), stamp, out)
                pos += PACKET_BYTES
            else:
                self._run += 1
                pos += 1
        del buf[:pos]
        return out

    def flush(self, stamp: Stamp) -> list[Message]:
        out: list[Message] = []
        self._run += len(self._buf)
        self._buf.clear()
        self._end_run()
        if self._pending:
            self._emit(_concat(self._pending), out)
            self._pending = []
        self._last_az = None
        return out
