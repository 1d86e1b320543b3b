"""SICK LMDscandata telegrams in CoLa-A (ASCII) and CoLa-B (binary) framing.

CoLa-B: ``02 02 02 02``, u32 big-endian payload length, payload, one byte XOR of the payload.
CoLa-A: ``02``, space-separated tokens (numbers in upper-case hex, signed ones two's
complement; a few decimal with sign), ``03``; no checksum. The payload of a scan is the
command ``sSN LMDscandata`` (or the poll reply ``sRA LMDscandata``) and, in this order, the
header fields, the 16-bit and 8-bit output channels (``DIST1``, ``RSSI1`` ...: scale, offset,
start angle in 1/10000 degree, step, count, values) and optional blocks (position, name,
comment, time, event), each after a u16 flag.

Angles: SICK counts 0 degrees at the sensor's right with 90 straight ahead; LaserScan angles
are counter-clockwise from forward, so ``angle_offset_deg`` defaults to -90.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from cslam_drivers.framing import ParseError, Resyncing, intact_frame_inside
from cslam_drivers.transport.capture import SkippedPart, count_skipped
from cslam_hil.messages import LaserScan, Message, Stamp

__all__ = [
    "ColaADecoder",
    "ColaBDecoder",
    "ScanTelegram",
    "encode_cola_b",
    "encode_scandata",
    "parse_cola_a",
    "parse_cola_b",
    "parse_scan_payload",
    "sick_capture_payloads",
]

_SCAN_COMMANDS = (b"sSN LMDscandata ", b"sRA LMDscandata ")
_MAX_TELEGRAM = 1 << 20
_F32 = struct.Struct(">f")


@dataclass(frozen=True, slots=True)
class ScanTelegram:
    """Header fields of a scan that LaserScan does not carry, kept for diagnostics."""

    version: int
    device_number: int
    serial_number: int
    device_status: tuple[int, int]
    telegram_counter: int
    scan_counter: int
    time_since_start_us: int
    time_of_transmission_us: int
    scan_frequency_hz: float
    measurement_frequency_hz: float
    channels: tuple[str, ...]


class _Reader(Protocol):
    def fields(self, layout: struct.Struct) -> tuple[Any, ...]: ...
    def u8(self) -> int: ...
    def u16(self) -> int: ...
    def u32(self) -> int: ...
    def i32(self) -> int: ...
    def f32(self) -> float: ...
    def name(self) -> str: ...
    def values(self, count: int, width: int) -> np.ndarray[Any, Any]: ...
    def done(self) -> bool: ...


class _Binary:
    __slots__ = ("_d", "_p")

    def __init__(self, data: bytes, pos: int) -> None:
        self._d = data
        self._p = pos

    def _take(self, fmt: str, size: int) -> Any:
        if self._p + size > len(self._d):
            raise ParseError("telegram ends inside a field")
        v = struct.unpack_from(fmt, self._d, self._p)[0]
        self._p += size
        return v

    def fields(self, layout: struct.Struct) -> tuple[Any, ...]:
        """Consecutive fields in one unpack (a scan's header is some twenty)."""
        if self._p + layout.size > len(self._d):
            raise ParseError("telegram ends inside a field")
        v = layout.unpack_from(self._d, self._p)
        self._p += layout.size
        return v

    def u8(self) -> int:
        return int(self._take(">B", 1))

    def u16(self) -> int:
        return int(self._take(">H", 2))

    def u32(self) -> int:
        return int(self._take(">I", 4))

    def i32(self) -> int:
        return int(self._take(">i", 4))

    def f32(self) -> float:
        return float(self._take(">f", 4))

    def name(self) -> str:
        if self._p + 5 > len(self._d):
            raise ParseError("telegram ends inside a channel name")
        raw = self._d[self._p : self._p + 5]
        self._p += 5
        try:
            return raw.decode("ascii")
        except UnicodeDecodeError:
            raise ParseError("channel name is not ASCII") from None

    def values(self, count: int, width: int) -> np.ndarray[Any, Any]:
        size = count * width
        if self._p + size > len(self._d):
            raise ParseError("telegram ends inside channel data")
        out = np.frombuffer(self._d, ">u2" if width == 2 else "u1", count, self._p)
        self._p += size
        return out

    def done(self) -> bool:
        return self._p >= len(self._d)


class _Ascii:
    __slots__ = ("_i", "_t")

    def __init__(self, tokens: list[bytes]) -> None:
        self._t = tokens
        self._i = 0

    def _next(self) -> bytes:
        if self._i >= len(self._t):
            raise ParseError("telegram ends inside a field")
        tok = self._t[self._i]
        self._i += 1
        return tok

    def fields(self, layout: struct.Struct) -> tuple[Any, ...]:
        """The fields of a binary layout, one token each, read as their types."""
        read = {"B": self.u8, "H": self.u16, "I": self.u32, "i": self.i32, "f": self.f32}
        return tuple(read[c]() for c in layout.format.lstrip("<>!="))

    def _int(self) -> int:
        tok = self._next()
        try:
            if tok[:1] in (b"+", b"-"):
                return int(tok)
            return int(tok, 16)
        except ValueError:
            raise ParseError(f"bad number {tok[:16]!r}") from None

    def u8(self) -> int:
        return self._ranged(0xFF)

    def u16(self) -> int:
        return self._ranged(0xFFFF)

    def u32(self) -> int:
        return self._ranged(0xFFFFFFFF)

    def _ranged(self, top: int) -> int:
        v = self._int()
        if not 0 <= v <= top:
            raise ParseError("number out of range")
        return v

    def i32(self) -> int:
        v = self._int()
        if v > 0x7FFFFFFF:
            v -= 1 << 32
        if not -(1 << 31) <= v < (1 << 31):
            raise ParseError("number out of range")
        return v

    def f32(self) -> float:
        tok = self._next()
        if len(tok) != 8:
            raise ParseError("float is not 8 hex digits")
        try:
            return float(_F32.unpack(bytes.fromhex(tok.decode("ascii")))[0])
        except (ValueError, UnicodeDecodeError):
            raise ParseError("bad float") from None

    def name(self) -> str:
        tok = self._next()
        try:
            return tok.decode("ascii")
        except UnicodeDecodeError:
            raise ParseError("channel name is not ASCII") from None

    def values(self, count: int, width: int) -> np.ndarray[Any, Any]:
        if self._i + count > len(self._t):
            raise ParseError("telegram ends inside channel data")
        toks = self._t[self._i : self._i + count]
        self._i += count
        try:
            values = [int(t, 16) for t in toks]
        except ValueError:
            raise ParseError("bad channel value") from None
        top = 1 << (8 * width)
        # Range-checked as Python ints: a long hex token must not overflow numpy's int64.
        if values and (min(values) < 0 or max(values) >= top):
            raise ParseError("channel value out of range")
        return np.array(values, dtype=np.int64)

    def done(self) -> bool:
        return self._i >= len(self._t)


# A scan telegram's fixed header as read, up to the encoder count (a channel's fields after
# its name are _CHANNEL).
_HEAD_IN = struct.Struct(">HHIBBHHIIBBBBHIIH")


def _scan(r: _Reader, stamp: Stamp, angle_offset_deg: float) -> LaserScan:
    (
        version,
        device_number,
        serial,
        status0,
        status1,
        telegram_counter,
        scan_counter,
        t_start,
        t_tx,
        *_io,  # digital inputs (two tokens in CoLa-A) and outputs, reserved (layer angle)
        scan_freq_raw,
        meas_freq_raw,
        encoders,
    ) = r.fields(_HEAD_IN)
    status = (status0, status1)
    scan_freq = scan_freq_raw / 100.0
    meas_freq = meas_freq_raw * 100.0
    for _ in range(encoders):  # encoders: position, speed
        r.u32()
        r.u16()
    channels: dict[str, tuple[float, float, int, int, np.ndarray[Any, Any]]] = {}
    for width in (2, 1):
        count = r.u16()
        if count > 16:
            raise ParseError("implausible channel count")
        for _ in range(count):
            name = r.name()
            scale, offset, start, step, n = r.fields(_CHANNEL)
            channels[name] = (float(scale), float(offset), start, step, r.values(n, width))
    device_ns = None
    # Optional blocks; the time block is read only when the ones before it are absent
    # (their layout varies by device and they are not used here).
    if not r.done() and r.u16() == 0 and r.u16() == 0:
        comment = r.u16()
        if comment == 0 and r.u16() == 1:
            year, month, day = r.u16(), r.u8(), r.u8()
            hh, mm, ss, us = r.u8(), r.u8(), r.u8(), r.u32()
            # An unset scanner clock reads 1970: that is not a UTC time.
            if year >= 2000:
                try:
                    t = _dt.datetime(year, month, day, hh, mm, ss, tzinfo=_dt.UTC)
                    device_ns = int(t.timestamp()) * 1_000_000_000 + us * 1000
                except ValueError:
                    device_ns = None
    dist = channels.get("DIST1")
    if dist is None:
        raise ParseError("scan without a DIST1 channel")
    scale, offset, start, step, raw = dist
    if not (math.isfinite(scale) and math.isfinite(offset)) or scale <= 0:
        raise ParseError("bad DIST1 scale")
    if step == 0 and raw.size > 1:
        raise ParseError("zero angular step")
    ranges = (raw.astype(np.float64) * scale + offset) / 1000.0
    ranges = np.where(raw == 0, np.nan, ranges).astype(np.float32)
    ranges.setflags(write=False)
    intensities = None
    rssi = channels.get("RSSI1")
    if rssi is not None and rssi[4].shape == raw.shape:
        intensities = (rssi[4].astype(np.float64) * rssi[0] + rssi[1]).astype(np.float32)
        intensities.setflags(write=False)
    period_ns = round(1e9 / scan_freq) if scan_freq > 0 else None
    inc_ns = round(1e9 / meas_freq) if meas_freq > 0 else None
    _ = (version, device_number, serial, status, telegram_counter, t_tx)
    return LaserScan(
        host_mono_ns=stamp.host_mono_ns,
        host_utc_ns=stamp.host_utc_ns,
        device_ns=device_ns,
        ranges_m=ranges,
        angle_start_rad=math.radians(start / 10000.0 + angle_offset_deg),
        angle_increment_rad=math.radians(step / 10000.0),
        intensities=intensities,
        scan_period_ns=period_ns,
        time_increment_ns=inc_ns,
        scan_counter=scan_counter,
        sensor_time_us=t_start,
        source="SICK",
    )


def parse_scan_payload(
    payload: bytes, stamp: Stamp, *, binary: bool, angle_offset_deg: float = -90.0
) -> LaserScan | None:
    """Decode a telegram payload (between the framing). None for other commands."""
    if not payload.startswith(_SCAN_COMMANDS):
        return None
    if binary:
        return _scan(_Binary(payload, len(_SCAN_COMMANDS[0])), stamp, angle_offset_deg)
    tokens = payload.split(b" ")[2:]
    return _scan(_Ascii(tokens), stamp, angle_offset_deg)


def parse_cola_b(
    telegram: bytes, stamp: Stamp, angle_offset_deg: float = -90.0
) -> LaserScan | None:
    """Decode one whole CoLa-B telegram; None if it is not a scan. Raises ParseError."""
    if len(telegram) < 9 or telegram[:4] != b"\x02\x02\x02\x02":
        raise ParseError("no CoLa-B start")
    n = int.from_bytes(telegram[4:8], "big")
    if len(telegram) != n + 9:
        raise ParseError("length does not match")
    payload = telegram[8 : 8 + n]
    if _xor(payload) != telegram[-1]:
        raise ParseError("checksum mismatch")
    return parse_scan_payload(payload, stamp, binary=True, angle_offset_deg=angle_offset_deg)


def parse_cola_a(
    telegram: bytes, stamp: Stamp, angle_offset_deg: float = -90.0
) -> LaserScan | None:
    """Decode one CoLa-A telegram (STX ... ETX); None if it is not a scan."""
    if len(telegram) < 2 or telegram[0] != 0x02 or telegram[-1] != 0x03:
        raise ParseError("no CoLa-A STX/ETX")
    return parse_scan_payload(
        telegram[1:-1], stamp, binary=False, angle_offset_deg=angle_offset_deg
    )


def _xor(data: bytes) -> int:
    if not data:
        return 0
    a = np.frombuffer(data, np.uint8)
    return int(np.bitwise_xor.reduce(a))


def encode_cola_b(payload: bytes) -> bytes:
    """A CoLa-B telegram around ``payload``: start, u32 length, XOR checksum."""
    if not payload or len(payload) > _MAX_TELEGRAM:
        raise ValueError(f"a CoLa-B payload is 1 to {_MAX_TELEGRAM} bytes")
    return b"\x02\x02\x02\x02" + len(payload).to_bytes(4, "big") + payload + bytes([_xor(payload)])


_SCAN_HEAD = struct.Struct(">HHIBBHHIIBBBBHIIHH")
_CHANNEL = struct.Struct(">ffiHH")


def encode_scandata(
    telegram: ScanTelegram, start_angle: int, step: int, ranges_mm: ArrayLike
) -> bytes:
    """The payload of a binary ``sSN LMDscandata`` (frame it with :func:`encode_cola_b`)
    with one 16-bit channel ``DIST1`` (scale 1, offset 0) and nothing else: no encoders, no
    8-bit channels, no optional blocks, digital I/O 0; what an LMS1xx streams with
    remission output off.

    ``start_angle`` and ``step`` in 1/10000 degree, SICK's own angles; ``ranges_mm`` the
    u16 distances (0: no echo). The header fields come from ``telegram`` (its
    ``channels`` are not read); frequencies are rounded to the wire's units (scan: 0.01
    Hz, measurement: 100 Hz).
    """
    ranges = np.asarray(ranges_mm)
    if ranges.ndim != 1 or ranges.size > 0xFFFF:
        raise ValueError("DIST1 is one row of at most 65535 ranges")
    if ranges.size and (ranges.min() < 0 or ranges.max() > 0xFFFF):
        raise ValueError("DIST1 ranges are u16 millimetres")
    head = _SCAN_COMMANDS[0] + _SCAN_HEAD.pack(
        telegram.version,
        telegram.device_number,
        telegram.serial_number,
        *telegram.device_status,
        telegram.telegram_counter & 0xFFFF,
        telegram.scan_counter & 0xFFFF,
        telegram.time_since_start_us & 0xFFFFFFFF,
        telegram.time_of_transmission_us & 0xFFFFFFFF,
        0,
        0,  # digital inputs
        0,
        0,  # digital outputs
        0,  # reserved
        round(telegram.scan_frequency_hz * 100),
        round(telegram.measurement_frequency_hz / 100),
        0,  # encoders
        1,  # 16-bit channels
    )
    channel = b"DIST1" + _CHANNEL.pack(1.0, 0.0, start_angle, step, ranges.size)
    # 8-bit channels, position, name, comment, time and event flags: none present.
    tail = bytes(12)
    return head + channel + ranges.astype(">u2").tobytes() + tail


class _SickDecoder(Resyncing):
    def __init__(self, angle_offset_deg: float = -90.0) -> None:
        super().__init__()
        self.ignored = 0  # valid telegrams that are not scans (replies, other events)
        self.angle_offset_deg = angle_offset_deg
        self._buf = bytearray()

    def _payload(self, payload: bytes, stamp: Stamp, binary: bool, out: list[Message]) -> None:
        self._garbage = False
        try:
            scan = parse_scan_payload(
                payload, stamp, binary=binary, angle_offset_deg=self.angle_offset_deg
            )
        except ParseError as e:
            self.stats.count_error(str(e))
            return
        if scan is None:
            self.ignored += 1
            return
        self.stats.frames += 1
        out.append(scan)

    def flush(self, stamp: Stamp) -> list[Message]:
        self._skip(len(self._buf))
        self._buf.clear()
        return []


def _intact_at(buf: bytearray, j: int, end: int) -> bool:
    """A CoLa-B telegram with a matching checksum at ``buf[j]``, ending by ``end``. Its
    payload must start as every command and answer does (``s``): ranges of 514 mm give
    ``02 02 02 02`` inside a scan, and an 8-bit checksum alone passes one time in 256."""
    if end - j < 10 or buf[j : j + 4] != b"\x02\x02\x02\x02" or buf[j + 8] != 0x73:
        return False
    length = int.from_bytes(buf[j + 4 : j + 8], "big")
    if length == 0 or end - j < length + 9:
        return False
    return _xor(bytes(buf[j + 8 : j + 8 + length])) == buf[j + 8 + length]


class ColaBDecoder(_SickDecoder):
    """CoLa-B stream decoder: start sequence, length, XOR checksum; resync on the next
    ``02 02 02 02`` after a bad telegram. As in PD0, a length is not waited for when an
    intact telegram already lies inside the span it claims ("length not confirmed")."""

    def flush(self, stamp: Stamp) -> list[Message]:
        """End of stream: an unfinished candidate may be a false start (its length was
        data) with intact telegrams behind it; search past it before dropping the rest."""
        out: list[Message] = []
        while self._buf:
            self._skip(1)
            del self._buf[:1]
            out += self.feed(b"", stamp)
        return out

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        self.stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[Message] = []
        pos, n = 0, len(buf)
        while True:
            start = buf.find(b"\x02\x02\x02\x02", pos)
            if start < 0:
                keep = max(pos, n - 3)
                self._skip(keep - pos)
                pos = keep
                break
            self._skip(start - pos)
            pos = start
            if n - pos < 8:
                break
            length = int.from_bytes(buf[pos + 4 : pos + 8], "big")
            if length == 0 or length > _MAX_TELEGRAM:
                self._skip(1)
                pos += 1
                continue
            if n - pos < length + 9:
                if not intact_frame_inside(buf, pos, n, b"\x02\x02\x02\x02", _intact_at):
                    break
                self.stats.count_error("length not confirmed")
                self._garbage = False
                self._skip(1)
                pos += 1
                continue
            payload = bytes(buf[pos + 8 : pos + 8 + length])
            if _xor(payload) != buf[pos + 8 + length]:
                inside = intact_frame_inside(
                    buf, pos, pos + length + 9, b"\x02\x02\x02\x02", _intact_at
                )
                self.stats.count_error("length not confirmed" if inside else "checksum mismatch")
                self._garbage = False
                self._skip(1)
                pos += 1
                continue
            self._payload(payload, stamp, True, out)
            pos += length + 9
        del buf[:pos]
        return out


class ColaADecoder(_SickDecoder):
    """CoLa-A stream decoder: STX ... ETX; bytes outside are resynchronizations, an STX
    inside a telegram restarts it."""

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        self.stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[Message] = []
        pos, n = 0, len(buf)
        while True:
            start = buf.find(b"\x02", pos)
            if start < 0:
                self._skip(n - pos)
                pos = n
                break
            self._skip(start - pos)
            pos = start
            end = buf.find(b"\x03", pos + 1)
            restart = buf.find(b"\x02", pos + 1, end if end >= 0 else n)
            if restart >= 0:
                self._garbage = False
                self._skip(restart - pos)
                pos = restart
                continue
            if end < 0:
                if n - pos > _MAX_TELEGRAM:
                    self._garbage = False
                    self._skip(n - pos)
                    pos = n
                break
            self._payload(bytes(buf[pos + 1 : end]), stamp, False, out)
            pos = end + 1
        del buf[:pos]
        return out


def _capture_entry(entry: object) -> tuple[float, bytes]:
    """One converter entry's (time, payload); ValueError when it is not such an entry."""
    try:
        tcp = entry["_source"]["layers"]["tcp"]  # type: ignore[index]
        hex_text = tcp["tcp.payload"]
        t = float(tcp["Timestamps"]["tcp.time_relative"])
    except (KeyError, TypeError, IndexError, OverflowError) as e:
        raise ValueError(f"not a TCP entry ({type(e).__name__})") from None
    if not isinstance(hex_text, str) or not math.isfinite(t) or t < 0.0:
        raise ValueError("no payload or no time")
    return t, bytes.fromhex(hex_text.replace(":", ""))


def sick_capture_payloads(
    path: str | Path, *, device_only: bool = True, skipped: list[SkippedPart] | None = None
) -> list[tuple[float, bytes]]:
    """The TCP payloads of a SICK capture converted to JSON (sick_scan_xd's
    pcap_json_converter: ``_source.layers.tcp.{tcp.payload, Timestamps.tcp.time_relative}``),
    as (seconds since capture start, bytes). ``device_only`` keeps what the scanner sent
    (replies ``sRA/sWA/sAN/sEA/sFA`` and events ``sSN``), dropping the host's commands.

    Entries of another shape (no TCP payload, a time that is no number) are stepped over
    and counted in ``skipped``; a file that is not a JSON list is a ValueError."""
    try:
        entries = json.loads(Path(path).read_bytes())
    except RecursionError:
        raise ValueError(f"{path}: JSON nested too deeply") from None
    except ValueError as e:  # not JSON, or not UTF-8
        raise ValueError(f"{path}: not a JSON capture ({e})") from None
    if not isinstance(entries, list):
        raise ValueError(f"{path}: not a JSON capture (a list of packets)")
    out: list[tuple[float, bytes]] = []
    for entry in entries:
        try:
            t, payload = _capture_entry(entry)
        except ValueError:
            count_skipped(skipped, "bad capture entry")
            continue
        if device_only and payload[:4] == b"\x02\x02\x02\x02":
            cmd = payload[8:11]
            if cmd in (b"sRN", b"sWN", b"sMN", b"sEN"):
                continue
        out.append((t, payload))
    return out
