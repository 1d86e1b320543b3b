"""Every intact record of a damaged MCAP file, and what was skipped to get them.

The ``mcap`` stream reader stops at the first record it cannot read: one flipped bit in
a chunk near the start of a log costs everything after it. This scan reads the file's
records itself (``opcode u8, length u64, content``), hands each chunk to the ``mcap``
package's own chunk reader with its CRC checked, and on a failure records what it skipped
(:class:`Skipped`: where, how many bytes, why) and goes on:

- a chunk whose content fails (CRC, decompression, a torn inner record) is skipped whole,
  and the scan continues right after it: its length field frames it;
- bytes that do not start a record (zeros written over the middle of a file, a length
  field that was hit and points nowhere) are skipped up to the next offset where a chunk
  reads back whole with a matching CRC, or a data-end record;
- a file cut short ends with its torn last record reported as skipped.

Channels and schemas come from the file's summary when its footer is intact (a closed
file), so the messages of a chunk that followed a lost channel definition keep their topic;
in a file cut short they are known only from the chunks that survived.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk

__all__ = ["SalvageReport", "Skipped", "salvage_records"]

_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = 9  # opcode u8 + length u64
_U64 = struct.Struct("<Q")
_U32 = struct.Struct("<I")
# Chunk content: start u64, end u64, uncompressed size u64, uncompressed crc u32,
# compression (u32 length + text), records (u64 length + bytes).
_CHUNK_FIXED = 8 + 8 + 8 + 4
_COMPRESSIONS = (b"", b"zstd", b"lz4")
_READABLE: dict[int, Any] = {
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.METADATA: Metadata,
    Opcode.DATA_END: DataEnd,
    Opcode.FOOTER: Footer,
}
_KNOWN_OPCODES = {int(o) for o in Opcode}


@dataclass(frozen=True, slots=True)
class Skipped:
    """Bytes of the file that yielded nothing."""

    offset: int
    length: int
    reason: str

    def __str__(self) -> str:
        return f"{self.length} bytes at offset {self.offset}: {self.reason}"


@dataclass
class SalvageReport:
    skipped: list[Skipped] = field(default_factory=list)
    chunks_read: int = 0
    chunks_skipped: int = 0
    complete: bool = False
    """The scan reached the footer without skipping anything."""
    unknown_channel_messages: int = 0
    """Messages whose channel's definition was lost (filled in by the caller that maps
    channels to topics; see :func:`cslam_hil.recording.reader.read_messages`)."""


def _summary_tables(data: Any) -> list[McapRecord]:
    """Schemas and channels of the summary section, when the footer at the end is intact."""
    n = len(data)
    footer_len = _RECORD_HEAD + 8 + 8 + 4
    if n < len(_MAGIC) * 2 + footer_len or data[n - len(_MAGIC) :] != _MAGIC:
        return []
    at = n - len(_MAGIC) - footer_len
    if data[at] != Opcode.FOOTER:
        return []
    (summary_start,) = _U64.unpack_from(data, at + _RECORD_HEAD)
    if not 0 < summary_start < at:
        return []
    out: list[McapRecord] = []
    pos = summary_start
    try:
        while pos < at:
            opcode = data[pos]
            (length,) = _U64.unpack_from(data, pos + 1)
            if pos + _RECORD_HEAD + length > at:
                return out
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                body = data[pos + _RECORD_HEAD : pos + _RECORD_HEAD + length]
                out.append(_READABLE[opcode].read(ReadDataStream(BytesIO(body))))
            pos += _RECORD_HEAD + length
    except Exception:  # a damaged summary: the chunks' own definitions will do
        return out
    return out


def _plausible_chunk(data: Any, pos: int, end: int) -> bool:
    """A cheap test that ``pos`` starts a chunk record (before the costly full read)."""
    if pos + _RECORD_HEAD + _CHUNK_FIXED + 4 > end or data[pos] != Opcode.CHUNK:
        return False
    (length,) = _U64.unpack_from(data, pos + 1)
    if pos + _RECORD_HEAD + length > end or length < _CHUNK_FIXED + 4 + 8:
        return False
    c = pos + _RECORD_HEAD + _CHUNK_FIXED
    (clen,) = _U32.unpack_from(data, c)
    return clen <= 4 and bytes(data[c + 4 : c + 4 + clen]) in _COMPRESSIONS


def _read_chunk(data: Any, pos: int, length: int) -> list[McapRecord]:
    stream = ReadDataStream(BytesIO(data[pos + _RECORD_HEAD : pos + _RECORD_HEAD + length]))
    chunk = Chunk.read(stream)
    return breakup_chunk(chunk, validate_crc=True)


def _resync(data: Any, start: int, end: int) -> tuple[int, list[McapRecord] | None]:
    """The next offset from ``start`` where an intact chunk (returned read) or a data-end
    record starts; ``end`` when there is none."""
    pos = start
    while pos < end:
        chunk_at = data.find(b"\x06", pos, end)
        end_at = data.find(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00", pos, end)
        candidates = [p for p in (chunk_at, end_at) if p >= 0]
        if not candidates:
            return end, None
        pos = min(candidates)
        if pos == end_at:
            return pos, None
        if _plausible_chunk(data, pos, end):
            (length,) = _U64.unpack_from(data, pos + 1)
            try:
                return pos, _read_chunk(data, pos, length)
            except Exception:
                pass
        pos += 1
    return end, None


def salvage_records(
    path: str | Path,
    report: SalvageReport,
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[McapRecord]:
    """The readable records of ``path`` in file order (chunks opened into their schemas,
    channels and messages; summary records are not yielded), filling ``report``;
    ``progress`` gets (bytes scanned, file size) every megabyte or so and at the end."""
    with Path(path).open("rb") as f:
        size = f.seek(0, 2)
        if size == 0:
            report.skipped.append(Skipped(0, 0, "empty file"))
            return
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            yield from _summary_tables(data)
            yield from _scan(data, size, report, progress)
            if progress is not None:
                progress(size, size)


def _scan(
    data: Any, size: int, report: SalvageReport, progress: Callable[[int, int], None] | None
) -> Iterator[McapRecord]:
    pos = 0
    shown = 0
    if data[: len(_MAGIC)] == _MAGIC:
        pos = len(_MAGIC)
    else:
        report.skipped.append(Skipped(0, min(size, len(_MAGIC)), "no MCAP magic"))
    while pos < size:
        if progress is not None and pos - shown > (1 << 20):
            shown = pos
            progress(pos, size)
        if pos + _RECORD_HEAD > size:
            report.skipped.append(Skipped(pos, size - pos, "torn record at the end"))
            return
        opcode = data[pos]
        (length,) = _U64.unpack_from(data, pos + 1)
        if opcode not in _KNOWN_OPCODES or length > size - pos - _RECORD_HEAD:
            if opcode in _KNOWN_OPCODES and _plausible_end(data, pos, size):
                report.skipped.append(Skipped(pos, size - pos, "torn record at the end"))
                return
            nxt, records = _resync(data, pos + 1, size)
            report.skipped.append(Skipped(pos, nxt - pos, "not a record (damaged bytes)"))
            if records is not None:
                report.chunks_read += 1
                yield from records
                (length,) = _U64.unpack_from(data, nxt + 1)
                pos = nxt + _RECORD_HEAD + length
            else:
                pos = nxt
            continue
        end = pos + _RECORD_HEAD + length
        if opcode == Opcode.CHUNK:
            try:
                records = _read_chunk(data, pos, length)
            except Exception as exc:
                report.chunks_skipped += 1
                report.skipped.append(
                    Skipped(pos, end - pos, f"damaged chunk ({type(exc).__name__}: {exc})")
                )
            else:
                report.chunks_read += 1
                yield from records
        elif opcode == Opcode.DATA_END:
            report.complete = not report.skipped
            return  # the summary follows: its tables were read first
        elif opcode in _READABLE or opcode == Opcode.MESSAGE:
            try:
                stream = ReadDataStream(BytesIO(data[pos + _RECORD_HEAD : end]))
                rec = (
                    Message.read(stream, length)
                    if opcode == Opcode.MESSAGE
                    else _READABLE[opcode].read(stream)
                )
            except Exception as exc:
                report.skipped.append(
                    Skipped(pos, end - pos, f"damaged record ({type(exc).__name__})")
                )
            else:
                yield rec
        pos = end
    report.skipped.append(Skipped(size, 0, "no data-end record (the file was cut short)"))


def _plausible_end(data: Any, pos: int, size: int) -> bool:
    """A known opcode whose length runs past the end, with nothing after it that reads:
    the last record of a file cut short (not damage in the middle)."""
    nxt, records = _resync(data, pos + 1, size)
    return nxt >= size and records is None
