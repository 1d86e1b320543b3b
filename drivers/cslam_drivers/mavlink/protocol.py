"""MAVLink v1/v2 stream framing over pymavlink's generated dialect classes.

Framing is ours, because a link decoder must resynchronize after garbage without losing the
next good frame: a frame start whose CRC fails costs one byte, not the frame length its
(possibly corrupt) header claims. Payloads are unpacked with the field tables pymavlink's
generator put in each message class (``unpacker``, ``orders``, ``lengths``) into that class,
so the result is exactly what ``MAVLink.decode`` would build. Nothing here reads environment
variables or touches ``mavutil``: the dialect is a module chosen by name.

CRC is CRC-16/MCRF4XX (reflected X.25, init 0xFFFF) over the frame after the magic byte plus
the message's CRC_EXTRA. ``binascii.crc_hqx`` computes the non-reflected CCITT CRC in C; the
reflected one is the same CRC over bit-reversed bytes with a bit-reversed result.
"""

from __future__ import annotations

import binascii
import importlib
import operator
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any, cast

from cslam_drivers.framing import ParseError, Resyncing

__all__ = [
    "MAGIC_V1",
    "MAGIC_V2",
    "MavlinkFrame",
    "MavlinkFramer",
    "load_dialect",
    "parse_mavlink",
    "x25_crc",
]

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_V1 = 6  # magic len seq sysid compid msgid
HEADER_V2 = 10  # magic len incompat compat seq sysid compid msgid[3]
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
MAX_FRAME = HEADER_V2 + 255 + 2 + SIGNATURE_LEN

_REVERSE_BITS = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


def _reverse16(x: int) -> int:
    return (_REVERSE_BITS[x & 0xFF] << 8) | _REVERSE_BITS[x >> 8]


def x25_crc(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of ``data`` continuing from ``crc`` (MAVLink's checksum)."""
    return _reverse16(binascii.crc_hqx(data.translate(_REVERSE_BITS), _reverse16(crc)))


def load_dialect(name: str = "ardupilotmega") -> ModuleType:
    """pymavlink's generated MAVLink 2 module for dialect ``name`` (it parses v1 too)."""
    if not name.isidentifier():
        raise ValueError(f"not a dialect name: {name!r}")
    try:
        return importlib.import_module(f"pymavlink.dialects.v20.{name}")
    except ImportError as exc:
        raise ValueError(f"unknown MAVLink dialect {name!r}: {exc}") from exc


@dataclass(frozen=True, slots=True)
class MavlinkFrame:
    """One checked frame: header fields, the decoded pymavlink message and the raw bytes."""

    version: int  # 1 or 2
    seq: int
    system_id: int
    component_id: int
    msg_id: int
    signed: bool  # carries a signature (not verified here: that needs the link's key)
    message: Any  # the dialect's MAVLink_<name>_message instance
    raw: bytes


class MavlinkFramer(Resyncing):
    """Finds MAVLink frames in a byte stream, checks them and decodes their payloads.

    ``feed`` takes any chunking; ``stats`` counts frames, rejected frame starts by reason
    (``crc``, ``unknown_msgid``, ``incompat_flags``, ``payload``) and the runs of bytes skipped
    to find the next frame.
    """

    def __init__(self, dialect: str | ModuleType = "ardupilotmega") -> None:
        self.dialect = load_dialect(dialect) if isinstance(dialect, str) else dialect
        self._map: dict[int, Any] = self.dialect.mavlink_map
        self._header_cls: Any = self.dialect.MAVLink_header
        super().__init__()
        self._buf = bytearray()
        self._plans: dict[int, _Plan] = {}

    def feed(self, data: bytes) -> list[MavlinkFrame]:
        self.stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[MavlinkFrame] = []
        i = 0
        n = len(buf)
        while i < n:
            b = buf[i]
            if b != MAGIC_V2 and b != MAGIC_V1:
                j2 = buf.find(MAGIC_V2, i)
                j1 = buf.find(MAGIC_V1, i)
                j = min(j for j in (j1, j2, n) if j >= 0)
                self._skip(j - i)
                i = j
                continue
            header = HEADER_V2 if b == MAGIC_V2 else HEADER_V1
            if n - i < header:
                break
            length = buf[i + 1]
            if b == MAGIC_V2:
                incompat = buf[i + 2]
                if incompat & ~IFLAG_SIGNED:
                    self._reject("incompat_flags")
                    i += 1
                    continue
                signed = bool(incompat & IFLAG_SIGNED)
                total = HEADER_V2 + length + 2 + (SIGNATURE_LEN if signed else 0)
                msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            else:
                signed = False
                total = HEADER_V1 + length + 2
                msg_id = buf[i + 5]
            if n - i < total:
                break
            try:
                frame = self._check(bytes(buf[i : i + total]), header, length, msg_id, signed)
            except ParseError as exc:
                self._reject(str(exc))
                i += 1
                continue
            out.append(frame)
            self.stats.frames += 1
            self._garbage = False
            i += total
        del buf[:i]
        return out

    def flush(self) -> list[MavlinkFrame]:
        """End of stream: frames still held behind a false start that cannot complete.

        A magic byte near the end whose header claims more bytes than will ever come is no
        frame: drop it and look again, until nothing is left.
        """
        out: list[MavlinkFrame] = []
        while self._buf:
            self._skip(1)
            del self._buf[:1]
            bytes_in = self.stats.bytes_in
            out += self.feed(b"")
            self.stats.bytes_in = bytes_in
        return out

    def _reject(self, reason: str) -> None:
        self.stats.count_error(reason)
        self._skip(1)

    def parse(self, raw: bytes) -> MavlinkFrame:
        """Check and decode exactly one frame; ParseError names what is wrong."""
        if len(raw) < HEADER_V1 + 2 or raw[0] not in (MAGIC_V1, MAGIC_V2):
            raise ParseError("no frame start")
        length = raw[1]
        if raw[0] == MAGIC_V2:
            if len(raw) < HEADER_V2 + 2:
                raise ParseError("length")
            if raw[2] & ~IFLAG_SIGNED:
                raise ParseError("incompat_flags")
            signed = bool(raw[2] & IFLAG_SIGNED)
            header = HEADER_V2
            total = HEADER_V2 + length + 2 + (SIGNATURE_LEN if signed else 0)
            msg_id = raw[7] | (raw[8] << 8) | (raw[9] << 16)
        else:
            signed, header, total, msg_id = False, HEADER_V1, HEADER_V1 + length + 2, raw[5]
        if len(raw) != total:
            raise ParseError("length")
        return self._check(bytes(raw), header, length, msg_id, signed)

    def _check(
        self, raw: bytes, header: int, length: int, msg_id: int, signed: bool
    ) -> MavlinkFrame:
        cls = self._map.get(msg_id)
        if cls is None:
            # Without the definition there is no CRC_EXTRA to check the frame against.
            raise ParseError("unknown_msgid")
        crc_end = header + length
        (crc,) = struct.unpack_from("<H", raw, crc_end)
        if x25_crc(raw[1:crc_end] + bytes((cls.crc_extra,))) != crc:
            raise ParseError("crc")
        try:
            message = self._unpack(cls, raw, header, length, crc)
        except (struct.error, TypeError, ValueError) as exc:
            raise ParseError("payload") from exc
        if header == HEADER_V2:
            version, seq, sysid, compid = 2, raw[4], raw[5], raw[6]
        else:
            version, seq, sysid, compid = 1, raw[2], raw[3], raw[4]
        message._header = self._header_cls(
            msg_id,
            raw[2] if version == 2 else 0,
            raw[3] if version == 2 else 0,
            length,
            seq,
            sysid,
            compid,
        )
        return MavlinkFrame(version, seq, sysid, compid, msg_id, signed, message, raw)

    def _plan(self, cls: Any) -> _Plan:
        plan = self._plans.get(cls.id)
        if plan is None:
            plan = self._plans[cls.id] = _Plan.of(cls)
        return plan

    def _unpack(self, cls: Any, raw: bytes, header: int, length: int, crc: int) -> Any:
        plan = self._plan(cls)
        payload = raw[header : header + length]
        if length < plan.size:
            # MAVLink 2 senders drop trailing zero bytes; receivers put them back.
            payload = payload + bytes(plan.size - length)
        elif length > plan.size:
            payload = payload[: plan.size]
        t = plan.unpacker.unpack(payload)
        values = list(plan.pick(t))
        for k in plan.strings:
            values[k] = values[k].rstrip(b"\x00")
        message = cls(*values)
        message._signed = False  # signatures are checked by the link layer, which has the key
        message._msgbuf = bytearray(raw)
        message._payload = raw[header : header + length]
        message._crc = crc
        return message


@dataclass(frozen=True, slots=True)
class _Plan:
    """How to turn one message type's unpacked wire tuple into its constructor arguments.

    Wire order sorts fields by type size; ``orders[k]`` is the wire position of the k-th
    field in XML order and ``lengths`` the struct items each wire field takes (arrays take
    several), as pymavlink's generator wrote them into the class.
    """

    unpacker: struct.Struct
    size: int
    pick: Callable[[tuple[Any, ...]], Sequence[Any]]
    strings: tuple[int, ...]  # argument positions holding char arrays

    @staticmethod
    def of(cls: Any) -> _Plan:
        unpacker: struct.Struct = cls.unpacker
        orders: list[int] = cls.orders
        lengths: list[int] = cls.lengths
        starts = [0] * len(lengths)
        acc = 0
        for k, n in enumerate(lengths):
            starts[k] = acc
            acc += n
        types: list[str] = cls.fieldtypes
        array_lengths: list[int] = cls.array_lengths
        strings = tuple(
            k
            for k, (ftype, alen) in enumerate(zip(types, array_lengths, strict=True))
            if ftype == "char" and alen > 0
        )
        spans: list[tuple[int, int]] = []
        for k, order in enumerate(orders):
            n = lengths[order]
            # A char array is one struct item ("50s"); a numeric array is n items.
            is_string = k in strings
            spans.append((starts[order], 1 if is_string or n == 1 else n))
        pick: Callable[[tuple[Any, ...]], Sequence[Any]]
        if all(n == 1 for _, n in spans):
            getter = operator.itemgetter(*[i for i, _ in spans])
            if len(spans) == 1:
                pick = lambda t: (getter(t),)  # noqa: E731 (itemgetter of one gives a scalar)
            else:
                pick = cast(Callable[[tuple[Any, ...]], Sequence[Any]], getter)
        else:
            pick = lambda t: [t[i] if n == 1 else list(t[i : i + n]) for i, n in spans]  # noqa: E731
        return _Plan(unpacker, unpacker.size, pick, strings)


_PARSERS: dict[str, MavlinkFramer] = {}


def parse_mavlink(raw: bytes, dialect: str = "ardupilotmega") -> MavlinkFrame:
    """One MAVLink v1/v2 frame, checked (length, flags, CRC with CRC_EXTRA) and decoded.

    Raises :class:`~cslam_drivers.framing.ParseError` whose text is the reason (``crc``,
    ``length``, ``unknown_msgid``, ...). Pure: the framer it uses keeps no state per call.
    """
    framer = _PARSERS.get(dialect)
    if framer is None:
        framer = _PARSERS[dialect] = MavlinkFramer(dialect)
    return framer.parse(raw)
