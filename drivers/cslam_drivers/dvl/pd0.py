"""Teledyne RDI PD0: binary ensembles (little-endian) from Workhorse, Explorer, Pathfinder and
Sentinel V instruments.

An ensemble is ``7F 7F``, u16 ``nbytes`` (from byte 0, without the checksum), a spare byte,
the number of data types N, N u16 offsets from byte 0, the data blocks, and a u16 checksum
equal to the sum of bytes ``[0, nbytes)`` mod 65536. Blocks are read by their offsets, never
by assumed sizes: their lengths differ between firmware (fixed leader 58/59/60 bytes,
variable leader 60/65/66/77, bottom track 81/85) and vendor blocks are skipped by offset.
"""

from __future__ import annotations

import datetime as _dt
import math
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

from cslam_drivers.framing import ParseError, Resyncing, intact_frame_inside
from cslam_hil.messages import (
    DvlFrame,
    DvlTracking,
    DvlVelocity,
    Message,
    Pd0BottomTrack,
    Pd0Ensemble,
    Pd0FixedLeader,
    Pd0VariableLeader,
    Stamp,
)

__all__ = [
    "BAD_VELOCITY",
    "Pd0Decoder",
    "bottom_track_velocity",
    "encode_bottom_track",
    "encode_fixed_leader",
    "encode_pd0",
    "encode_variable_leader",
    "parse_pd0",
    "pd0_checksum",
]

BAD_VELOCITY = -32768  # 0x8000: the instrument's "no valid velocity"

_HEADER = struct.Struct("<BBHBB")
_FIXED = struct.Struct("<BBHBBBBHHHBBBBHBBBBhhBBHHBBBxH")  # offsets 2..41
_VARIABLE = struct.Struct("<H7BBHHHHhhHh3BBBB8B")  # offsets 2..41
_BT_HEAD = struct.Struct("<HHBBBBH4x")  # offsets 2..15
_U32 = struct.Struct("<I")
_EPOCH = _dt.datetime(1970, 1, 1)
_MAX_TYPES = 40  # Sentinel V has 15; more than this is not a header


def pd0_checksum(data: bytes | memoryview, nbytes: int) -> int:
    """Sum of bytes [0, nbytes) mod 65536."""
    if nbytes > 256:
        return int(np.frombuffer(data, np.uint8, nbytes).sum(dtype=np.uint64)) & 0xFFFF
    return sum(data[:nbytes]) & 0xFFFF


def encode_pd0(blocks: Sequence[bytes]) -> bytes:
    """An ensemble around its data-type ``blocks`` (each starting with its u16 ID, in the
    order they go): header, offsets and checksum, the framing :func:`parse_pd0` reads."""
    if not 0 < len(blocks) <= _MAX_TYPES:
        raise ValueError(f"an ensemble holds 1 to {_MAX_TYPES} data types")
    offsets = []
    off = 6 + 2 * len(blocks)
    for block in blocks:
        if len(block) < 2:
            raise ValueError("a data-type block starts with its 2-byte ID")
        offsets.append(off)
        off += len(block)
    if off > 0xFFFF:
        raise ValueError("an ensemble is at most 65535 bytes")
    head = _HEADER.pack(0x7F, 0x7F, off, 0, len(blocks)) + struct.pack(f"<{len(blocks)}H", *offsets)
    body = head + b"".join(blocks)
    return body + struct.pack("<H", pd0_checksum(body, len(body)))


def encode_fixed_leader(f: Pd0FixedLeader) -> bytes:
    """The fixed leader block: 58 bytes (Explorer, Workhorse), 59 with ``beam_angle_deg``;
    the optional fields left None are written as 0."""
    b = bytearray(58 if f.beam_angle_deg is None else 59)  # ID 0x0000
    _FIXED.pack_into(
        b,
        2,
        f.firmware_version,
        f.firmware_revision,
        f.system_config,
        f.real_sim_flag,
        f.lag_length,
        f.num_beams,
        f.num_cells,
        f.pings_per_ensemble,
        f.cell_length_cm,
        f.blank_after_transmit_cm,
        f.profiling_mode,
        f.low_corr_threshold,
        f.num_code_repetitions,
        f.percent_good_min,
        f.error_velocity_max_mm_s,
        *f.time_between_pings,
        f.coord_transform,
        f.heading_alignment_cdeg,
        f.heading_bias_cdeg,
        f.sensor_source,
        f.sensors_available,
        f.bin1_distance_cm,
        f.transmit_pulse_length_cm,
        f.ref_layer_start_cell,
        f.ref_layer_end_cell,
        f.false_target_threshold,
        f.transmit_lag_distance_cm,
    )
    b[42:50] = (f.cpu_board_serial or 0).to_bytes(8, "little")
    struct.pack_into("<HB", b, 50, f.system_bandwidth or 0, f.system_power or 0)
    _U32.pack_into(b, 54, f.serial_number or 0)
    if f.beam_angle_deg is not None:
        b[58] = f.beam_angle_deg
    return bytes(b)


def encode_variable_leader(v: Pd0VariableLeader) -> bytes:
    """The variable leader block: 60 bytes (Explorer, Workhorse), 65 with ``rtc_y2k``; the
    optional fields left None are written as 0."""
    if not 0 <= v.ensemble_number < 1 << 24:
        raise ValueError("the ensemble number is 24 bits")
    b = bytearray(b"\x80\x00" + bytes(58 if v.rtc_y2k is None else 63))  # ID 0x0080
    _VARIABLE.pack_into(
        b,
        2,
        v.ensemble_number & 0xFFFF,
        *v.rtc,
        v.ensemble_number >> 16,
        v.bit_result,
        v.speed_of_sound_mps,
        v.transducer_depth_dm,
        v.heading_cdeg,
        v.pitch_cdeg,
        v.roll_cdeg,
        v.salinity_ppt,
        v.temperature_cc,
        *v.mpt,
        v.heading_std_deg,
        v.pitch_std_ddeg,
        v.roll_std_ddeg,
        *v.adc,
    )
    _U32.pack_into(b, 42, v.error_status or 0)
    _U32.pack_into(b, 48, v.pressure_dapa or 0)
    _U32.pack_into(b, 52, v.pressure_variance_dapa or 0)
    if v.rtc_y2k is not None:
        b[57:65] = bytes(v.rtc_y2k)
    return bytes(b)


def encode_bottom_track(
    bt: Pd0BottomTrack,
    *,
    reference_layer_dm: tuple[int, int, int] = (0, 0, 0),
    rssi: tuple[int, int, int, int] = (0, 0, 0, 0),
    gain: int = 0,
) -> bytes:
    """The 81-byte bottom-track block. The fields :class:`Pd0BottomTrack` does not keep
    come as arguments: the reference layer (minimum, near and far boundary, dm), each beam's
    RSSI amplitude and the gain; the reference layer's velocities are written as bad and
    its correlation, intensity and percent good as 0 (no water-reference data)."""
    b = bytearray(b"\x00\x06" + bytes(79))  # ID 0x0600
    _BT_HEAD.pack_into(
        b,
        2,
        bt.pings_per_ensemble,
        bt.delay_before_reacquire,
        bt.corr_mag_min,
        bt.eval_amp_min,
        bt.percent_good_min,
        bt.mode,
        bt.error_velocity_max_mm_s,
    )
    ranges = [int(r) for r in bt.range_cm]
    if len(ranges) != 4 or min(ranges) < 0 or max(ranges) >= 1 << 24:
        raise ValueError("bottom track has four 24-bit ranges")
    struct.pack_into("<4H", b, 16, *(r & 0xFFFF for r in ranges))
    struct.pack_into("<4h", b, 24, *(int(x) for x in bt.velocity_mm_s))
    b[32:36] = bytes(int(x) for x in bt.correlation)
    b[36:40] = bytes(int(x) for x in bt.eval_amplitude)
    b[40:44] = bytes(int(x) for x in bt.percent_good)
    struct.pack_into("<3H", b, 44, *reference_layer_dm)
    struct.pack_into("<4h", b, 50, *([BAD_VELOCITY] * 4))
    struct.pack_into("<H", b, 70, bt.max_depth_dm or 0)
    b[72:76] = bytes(rssi)
    b[76] = gain
    b[77:81] = bytes(r >> 16 for r in ranges)
    return bytes(b)


def _rtc_ns(year: int, month: int, day: int, h: int, m: int, s: int, cs: int) -> int | None:
    try:
        t = _dt.datetime(year, month, day, h, m, s)
    except ValueError:
        return None  # an unset clock (zeros) is not an error of the ensemble
    days = (t - _EPOCH).days
    secs = days * 86_400 + t.hour * 3600 + t.minute * 60 + t.second
    return secs * 1_000_000_000 + cs * 10_000_000


def _fixed(block: bytes | memoryview, size: int) -> Pd0FixedLeader:
    if size < 42:
        raise ParseError("fixed leader too short")
    v = _FIXED.unpack_from(block, 2)
    serial = bandwidth = power = sn = angle = None
    if size >= 50:
        serial = int.from_bytes(bytes(block[42:50]), "little")
    if size >= 52:
        bandwidth = int.from_bytes(bytes(block[50:52]), "little")
    if size >= 53:
        power = block[52]
    if size >= 58:
        sn = _U32.unpack_from(block, 54)[0]
    if size >= 59:
        angle = block[58]
    return Pd0FixedLeader(
        firmware_version=v[0],
        firmware_revision=v[1],
        system_config=v[2],
        real_sim_flag=v[3],
        lag_length=v[4],
        num_beams=v[5],
        num_cells=v[6],
        pings_per_ensemble=v[7],
        cell_length_cm=v[8],
        blank_after_transmit_cm=v[9],
        profiling_mode=v[10],
        low_corr_threshold=v[11],
        num_code_repetitions=v[12],
        percent_good_min=v[13],
        error_velocity_max_mm_s=v[14],
        time_between_pings=(v[15], v[16], v[17]),
        coord_transform=v[18],
        heading_alignment_cdeg=v[19],
        heading_bias_cdeg=v[20],
        sensor_source=v[21],
        sensors_available=v[22],
        bin1_distance_cm=v[23],
        transmit_pulse_length_cm=v[24],
        ref_layer_start_cell=v[25],
        ref_layer_end_cell=v[26],
        false_target_threshold=v[27],
        transmit_lag_distance_cm=v[28],
        cpu_board_serial=serial,
        system_bandwidth=bandwidth,
        system_power=power,
        serial_number=sn,
        beam_angle_deg=angle,
    )


def _variable(block: bytes | memoryview, size: int) -> Pd0VariableLeader:
    if size < 42:
        raise ParseError("variable leader too short")
    v = _VARIABLE.unpack_from(block, 2)
    err = pressure = variance = None
    y2k = None
    if size >= 46:
        err = _U32.unpack_from(block, 42)[0]
    if size >= 56:
        pressure = _U32.unpack_from(block, 48)[0]
        variance = _U32.unpack_from(block, 52)[0]
    if size >= 65:
        y2k = tuple(block[57:65])
    return Pd0VariableLeader(
        ensemble_number=v[0] + 65536 * v[8],
        rtc=(v[1], v[2], v[3], v[4], v[5], v[6], v[7]),
        bit_result=v[9],
        speed_of_sound_mps=v[10],
        transducer_depth_dm=v[11],
        heading_cdeg=v[12],
        pitch_cdeg=v[13],
        roll_cdeg=v[14],
        salinity_ppt=v[15],
        temperature_cc=v[16],
        mpt=(v[17], v[18], v[19]),
        heading_std_deg=v[20],
        pitch_std_ddeg=v[21],
        roll_std_ddeg=v[22],
        adc=tuple(v[23:31]),
        error_status=err,
        pressure_dapa=pressure,
        pressure_variance_dapa=variance,
        rtc_y2k=y2k,  # type: ignore[arg-type]
    )


def _array(
    block: bytes | memoryview, size: int, dtype: str, cells: int, beams: int
) -> np.ndarray[Any, Any]:
    count = cells * beams
    width = np.dtype(dtype).itemsize
    if size < 2 + count * width:
        raise ParseError("profile block shorter than cells x beams")
    out = np.frombuffer(block, dtype, count, 2).reshape(cells, beams).copy()
    out.setflags(write=False)
    return out


def _ro(values: np.ndarray) -> np.ndarray[Any, Any]:
    values.setflags(write=False)
    return values


def _bottom_track(block: bytes | memoryview, size: int) -> Pd0BottomTrack:
    if size < 44:
        raise ParseError("bottom track too short")
    h = _BT_HEAD.unpack_from(block, 2)
    ranges = np.frombuffer(block, "<u2", 4, 16).astype(np.uint32)
    if size >= 81:
        ranges += np.frombuffer(block, np.uint8, 4, 77).astype(np.uint32) << 16
    max_depth = int.from_bytes(bytes(block[70:72]), "little") if size >= 72 else None
    return Pd0BottomTrack(
        pings_per_ensemble=h[0],
        delay_before_reacquire=h[1],
        corr_mag_min=h[2],
        eval_amp_min=h[3],
        percent_good_min=h[4],
        mode=h[5],
        error_velocity_max_mm_s=h[6],
        range_cm=_ro(ranges),
        velocity_mm_s=_ro(np.frombuffer(block, "<i2", 4, 24).copy()),
        correlation=_ro(np.frombuffer(block, np.uint8, 4, 32).copy()),
        eval_amplitude=_ro(np.frombuffer(block, np.uint8, 4, 36).copy()),
        percent_good=_ro(np.frombuffer(block, np.uint8, 4, 40).copy()),
        max_depth_dm=max_depth,
    )


def _header(data: bytes | memoryview) -> tuple[int, list[int]]:
    """Validate the header; return nbytes and the block offsets."""
    if len(data) < 6:
        raise ParseError("shorter than a header")
    hid, src, nbytes, _, ntypes = _HEADER.unpack_from(data, 0)
    if hid != 0x7F or src != 0x7F:
        raise ParseError("no 7F 7F header")
    if ntypes == 0 or ntypes > _MAX_TYPES or nbytes < 6 + 2 * ntypes:
        raise ParseError("implausible header")
    if len(data) < 6 + 2 * ntypes:
        raise ParseError("shorter than a header")
    offsets = list(struct.unpack_from(f"<{ntypes}H", data, 6))
    prev = 6 + 2 * ntypes
    for off in offsets:
        if off < prev or off + 2 > nbytes:
            raise ParseError("block offsets out of order or outside the ensemble")
        prev = off + 2
    return nbytes, offsets


def parse_pd0(ensemble: bytes, stamp: Stamp) -> Pd0Ensemble:
    """Decode one whole ensemble (header through checksum). Raises ParseError."""
    nbytes, offsets = _header(ensemble)
    if len(ensemble) < nbytes + 2:
        raise ParseError("truncated ensemble")
    want = int.from_bytes(ensemble[nbytes : nbytes + 2], "little")
    if pd0_checksum(ensemble, nbytes) != want:
        raise ParseError("checksum mismatch")
    return _decode(ensemble, nbytes, offsets, stamp)


def _decode(data: bytes, nbytes: int, offsets: list[int], stamp: Stamp) -> Pd0Ensemble:
    fixed = variable = bt = None
    vel = corr = echo = pg = status = None
    other: list[int] = []
    ends = [*offsets[1:], nbytes]
    for off, end in zip(offsets, ends, strict=True):
        block = memoryview(data)[off:end]
        size = end - off
        bid = block[0] | (block[1] << 8)
        if bid == 0x0000:
            fixed = _fixed(block, size)
        elif bid == 0x0080:
            variable = _variable(block, size)
        elif bid == 0x0600:
            bt = _bottom_track(block, size)
        elif bid in (0x0100, 0x0200, 0x0300, 0x0400, 0x0500):
            if fixed is None:
                raise ParseError("profile block before the fixed leader")
            cells, beams = fixed.num_cells, fixed.num_beams
            if bid == 0x0100:
                vel = _array(block, size, "<i2", cells, beams)
            elif bid == 0x0200:
                corr = _array(block, size, "u1", cells, beams)
            elif bid == 0x0300:
                echo = _array(block, size, "u1", cells, beams)
            elif bid == 0x0400:
                pg = _array(block, size, "u1", cells, beams)
            else:
                status = _array(block, size, "u1", cells, beams)
        else:
            other.append(bid)
    if fixed is None or variable is None:
        raise ParseError("ensemble without fixed and variable leaders")
    return Pd0Ensemble(
        host_mono_ns=stamp.host_mono_ns,
        host_utc_ns=stamp.host_utc_ns,
        device_ns=_ensemble_time_ns(variable),
        fixed=fixed,
        variable=variable,
        velocity_mm_s=vel,
        correlation=corr,
        echo_intensity=echo,
        percent_good=pg,
        status=status,
        bottom_track=bt,
        other_block_ids=tuple(other),
    )


def _ensemble_time_ns(v: Pd0VariableLeader) -> int | None:
    if v.rtc_y2k is not None:
        c, y, mo, d, h, mi, s, cs = v.rtc_y2k
        t = _rtc_ns(100 * c + y, mo, d, h, mi, s, cs)
        if t is not None:
            return t
    y, mo, d, h, mi, s, cs = v.rtc
    # The two-digit RTC year of pre-Y2K-clock firmware: 80..99 -> 19xx.
    return _rtc_ns((1900 if y >= 80 else 2000) + y, mo, d, h, mi, s, cs)


def _beam_angle_deg(f: Pd0FixedLeader) -> float | None:
    code = (f.system_config >> 8) & 0x03
    if code < 3:
        return (15.0, 20.0, 30.0)[code]
    return float(f.beam_angle_deg) if f.beam_angle_deg else None


def bottom_track_velocity(ens: Pd0Ensemble) -> DvlVelocity | None:
    """The vehicle's velocity over the bottom from an ensemble's bottom track (None if it has
    none). PD0 reports the bottom's velocity relative to the instrument: negated here."""
    bt = ens.bottom_track
    if bt is None:
        return None
    frame = ens.fixed.frame
    raw = [int(x) for x in bt.velocity_mm_s]
    bad = [x == BAD_VELOCITY for x in raw]
    ranges = tuple(None if r == 0 else int(r) / 100.0 for r in bt.range_cm)
    velocity: tuple[float, float, float] | None = None
    valid = False
    beam_vel: tuple[float | None, ...] = ()
    err: float | None = None
    three_beam = None
    if frame is DvlFrame.BEAM:
        beam_vel = tuple(None if b else -x / 1000.0 for x, b in zip(raw, bad, strict=True))
    else:
        if not any(bad[:3]):
            velocity = (-raw[0] / 1000.0, -raw[1] / 1000.0, -raw[2] / 1000.0)
            valid = True
            three_beam = bad[3]
            err = None if bad[3] else raw[3] / 1000.0
    good = [r for r in ranges if r is not None]
    angle = _beam_angle_deg(ens.fixed)
    altitude = None
    if good and angle is not None:
        altitude = sum(good) / len(good) * math.cos(math.radians(angle))
    var = ens.variable
    return DvlVelocity(
        host_mono_ns=ens.host_mono_ns,
        host_utc_ns=ens.host_utc_ns,
        device_ns=ens.device_ns,
        velocity_mps=velocity,
        frame=frame,
        valid=valid,
        tracking=DvlTracking.BOTTOM,
        error_velocity_mps=err,
        altitude_m=altitude,
        beam_ranges_m=ranges,
        beam_velocities_mps=beam_vel,
        three_beam_solution=three_beam,
        speed_of_sound_mps=float(var.speed_of_sound_mps),
        temperature_c=var.temperature_cc / 100.0,
        ensemble_number=var.ensemble_number,
        source="PD0",
    )


def _intact_at(buf: bytearray, j: int, end: int) -> bool:
    """An ensemble with a plausible header and a matching checksum at ``buf[j]``, ending
    at or before ``end``."""
    if end - j < 6:
        return False
    _hid, _src, nbytes, _, ntypes = _HEADER.unpack_from(buf, j)
    if ntypes == 0 or ntypes > _MAX_TYPES or nbytes < 6 + 2 * ntypes or end - j < nbytes + 2:
        return False
    frame = bytes(buf[j : j + nbytes])
    try:
        _header(frame)  # offsets in order too: random bytes rarely pass both checks
    except ParseError:
        return False
    want: int = buf[j + nbytes] | (buf[j + nbytes + 1] << 8)
    return pd0_checksum(frame, nbytes) == want


class Pd0Decoder(Resyncing):
    """PD0 stream decoder. Emits each ensemble as :class:`Pd0Ensemble`, followed by a
    :class:`DvlVelocity` when it has bottom track (``velocities=False`` turns that off).

    Resynchronization: look for ``7F 7F`` with a plausible header; accept only when the
    checksum matches (``7F 7F`` occurs inside data). A plausible header whose checksum fails
    is one error, and the search goes on from its next byte, so the next intact ensemble
    is found however the bad one was damaged. A header's length is not waited for when an
    intact ensemble already lies inside the span it claims: a few bytes of line noise
    that look like a header with a 64 kB length would otherwise hold every ensemble behind
    them until 64 kB more arrived (seconds), then release them late. Such a header is a
    "length not confirmed" error, decided by the bytes alone, so the chunking of the
    stream does not change the outcome.
    """

    def __init__(self, *, velocities: bool = True) -> None:
        super().__init__()
        self._velocities = velocities
        self._buf = bytearray()

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        st = self.stats
        st.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[Message] = []
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(b"\x7f\x7f", pos)
            if start < 0:
                # Keep a trailing 7F: it may start the next header.
                keep = n - 1 if n > pos and buf[n - 1] == 0x7F else n
                self._skip(keep - pos)
                pos = keep
                break
            self._skip(start - pos)
            pos = start
            if n - pos < 6:
                break
            _hid, _src, nbytes, _, ntypes = _HEADER.unpack_from(buf, pos)
            if ntypes == 0 or ntypes > _MAX_TYPES or nbytes < 6 + 2 * ntypes:
                self._skip(1)
                pos += 1
                continue
            if n - pos < nbytes + 2:
                if not intact_frame_inside(buf, pos, n, b"\x7f\x7f", _intact_at):
                    break
                st.count_error("length not confirmed")
                self._garbage = False
                self._skip(1)
                pos += 1
                continue
            frame = bytes(buf[pos : pos + nbytes + 2])
            try:
                _, offsets = _header(frame)
            except ParseError:
                self._skip(1)
                pos += 1
                continue
            want = frame[nbytes] | (frame[nbytes + 1] << 8)
            if pd0_checksum(frame, nbytes) != want:
                inside = intact_frame_inside(buf, pos, pos + nbytes + 2, b"\x7f\x7f", _intact_at)
                st.count_error("length not confirmed" if inside else "checksum mismatch")
                self._garbage = False
                self._skip(1)
                pos += 1
                continue
            try:
                ens = _decode(frame, nbytes, offsets, stamp)
            except ParseError as e:
                st.count_error(str(e))
                self._garbage = False
                self._skip(nbytes + 2)
                pos += nbytes + 2
                continue
            self._garbage = False
            st.frames += 1
            out.append(ens)
            if self._velocities:
                v = bottom_track_velocity(ens)
                if v is not None:
                    out.append(v)
            pos += nbytes + 2
        del buf[:pos]
        return out

    def flush(self, stamp: Stamp) -> list[Message]:
        """End of stream. An unfinished candidate header may be a false one (its length
        field was data) with intact ensembles behind it: search past it before dropping the
        rest. A cut final ensemble is one "truncated ensemble" error."""
        out: list[Message] = []
        candidate = self._buf[:2] == b"\x7f\x7f"
        found = False
        while self._buf:
            self._skip(1)
            del self._buf[:1]
            got = self.feed(b"", stamp)
            found = found or bool(got)
            out += got
        if candidate and not found:
            self.stats.count_error("truncated ensemble")
        return out
