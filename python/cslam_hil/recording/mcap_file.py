"""An MCAP file written chunk by chunk, with the per-message path kept short.

The boat daemon writes some 300 messages a second. The ``mcap`` package's writer spends
most of its time per message in Python (a record object, seven small writes and a seek
into a ``BytesIO``, an index object), which was the largest single share of the daemon's
CPU that was not the filter (docs/running-on-a-boat.md, section 8). Here a message is one
``struct.pack`` of its 31-byte record head plus its bytes appended to the open chunk, and
its index entry a pair appended to a list; each chunk's message indexes are packed in one
call when the chunk closes. Every other record (header, schemas, channels, metadata, the
chunk record itself, the summary and footer) is written by the ``mcap`` package's own
record classes, so the file is laid out as its writer lays it out: schema and channel
records inside the chunk of their first message (a file cut short keeps the definitions
of every chunk that survived), each chunk followed by its message indexes, then the data
end, the summary (schemas, channels, statistics, chunk indexes, metadata indexes), the
summary offsets and the footer with the summary's CRC.

The format is the MCAP specification's (mcap.dev/spec): a record is an opcode byte, a
u64 length and its content; a message is channel id u16, sequence u32, log time u64,
publish time u64 and the data; a message index is the channel id u16, the byte length
u32 of its (log time u64, offset u64) pairs, offsets into the chunk's uncompressed
records.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from collections.abc import Sequence
from typing import BinaryIO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

__all__ = ["COMPRESSIONS", "McapFileWriter"]

MAGIC = b"\x89MCAP0\r\n"
COMPRESSIONS = ("zstd", "lz4", "none")
# opcode u8, record length u64, channel id u16, sequence u32, log time u64, publish u64.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9
_FOOTER_HEAD = struct.Struct("<BQQQ")


class McapFileWriter:
    """Writes one MCAP file to ``stream`` (binary, positioned at its start).

    ``chunk_size``: a chunk closes once its uncompressed records pass this many bytes
    (and at every :meth:`flush`). ``compression``: "zstd", "lz4" or "none".
    """

    def __init__(self, stream: BinaryIO, *, chunk_size: int, compression: str = "zstd") -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = "" if compression == "none" else compression
        self._zstd = zstandard.ZstdCompressor() if compression == "zstd" else None
        self._offset = 0  # bytes written to the stream
        # The open chunk: its records, their length, message times and indexes.
        self._pieces: list[bytes] = []
        self._size = 0
        self._messages = 0
        self._start_ns = 0
        self._end_ns = 0
        self._index: dict[int, list[int]] = {}  # channel -> flat (log time, offset) pairs
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._message_count = 0
        self._first_ns = 0
        self._last_ns = 0
        self._channel_counts: defaultdict[int, int] = defaultdict(int)

    # --- records ---------------------------------------------------------------------------

    def start(self, *, profile: str, library: str) -> None:
        self._out(MAGIC)
        self._out(_record(Header(profile=profile, library=library)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record, outside any chunk (after what the open chunk holds)."""
        self._close_chunk()
        record = _record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(
            MetadataIndex(offset=self._offset, length=len(record), name=name)
        )
        self._out(record)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._add_record(_record(schema))
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        self._channels.append(channel)
        self._add_record(_record(channel))
        return channel.id

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> None:
        head = _MESSAGE_HEAD.pack(
            Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time, publish_time
        )
        pairs = self._index.get(channel_id)
        if pairs is None:
            self._index[channel_id] = [log_time, self._size]
        else:
            pairs.append(log_time)
            pairs.append(self._size)
        self._pieces.append(head)
        self._pieces.append(data)
        self._size += len(head) + len(data)
        if self._messages == 0:
            self._start_ns = self._end_ns = log_time
        elif log_time < self._start_ns:
            self._start_ns = log_time
        elif log_time > self._end_ns:
            self._end_ns = log_time
        self._messages += 1
        self._channel_counts[channel_id] += 1
        if self._size > self._chunk_size:
            self._close_chunk()

    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and flush the stream."""
        self._close_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """The last chunk, the data end, the summary and the footer (the stream stays open)."""
        self._close_chunk()
        self._out(_record(DataEnd(data_section_crc=0)))
        summary_start = self._offset
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []
        stats = Statistics(
            message_count=self._message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._first_ns,
            message_end_time=self._last_ns,
            channel_message_counts=dict(self._channel_counts),
        )
        groups: list[tuple[Opcode, Sequence[McapRecord]]] = [
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [stats]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        for opcode, records in groups:
            if not records:
                continue  # an empty group: nothing for an offset to point at
            start = builder.count
            for r in records:
                r.write(builder)
            offsets.append(SummaryOffset(opcode, summary_start + start, builder.count - start))
        offset_start = summary_start + builder.count
        for o in offsets:
            o.write(builder)
        summary: bytes = builder.end()  # type: ignore[no-untyped-call]
        footer_head = _FOOTER_HEAD.pack(Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._out(summary)
        self._out(
            _record(
                Footer(
                    summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc
                )
            )
        )
        self._out(MAGIC)
        self._stream.flush()

    # --- internals -------------------------------------------------------------------------

    def _out(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def _add_record(self, record: bytes) -> None:
        """A schema or channel record, in the open chunk (the chunk of the next message)."""
        self._pieces.append(record)
        self._size += len(record)

    def _close_chunk(self) -> None:
        if self._messages == 0:
            return  # definitions without a message wait for the next chunk, as in mcap
        records = b"".join(self._pieces)
        if self._zstd is not None:
            data = self._zstd.compress(records)
        elif self._compression == "lz4":
            import lz4.frame  # type: ignore[import-untyped]  # only when asked for

            data = lz4.frame.compress(records)
        else:
            data = records
        chunk = _record(
            Chunk(
                compression=self._compression,
                data=data,
                message_start_time=self._start_ns,
                message_end_time=self._end_ns,
                uncompressed_crc=zlib.crc32(records),
                uncompressed_size=len(records),
            )
        )
        chunk_start = self._offset
        index_start = chunk_start + len(chunk)
        index_offsets: dict[int, int] = {}
        parts: list[bytes] = []
        at = index_start
        for cid, pairs in self._index.items():
            n = len(pairs)
            part = struct.pack(
                f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 2 + 4 + 8 * n, cid, 8 * n, *pairs
            )
            index_offsets[cid] = at
            at += len(part)
            parts.append(part)
        indexes = b"".join(parts)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=self._start_ns,
                message_end_time=self._end_ns,
                chunk_start_offset=chunk_start,
                chunk_length=len(chunk),
                message_index_offsets=index_offsets,
                message_index_length=len(indexes),
                compression=self._compression,
                compressed_size=len(data),
                uncompressed_size=len(records),
            )
        )
        if self._message_count == 0:
            self._first_ns, self._last_ns = self._start_ns, self._end_ns
        else:
            self._first_ns = min(self._first_ns, self._start_ns)
            self._last_ns = max(self._last_ns, self._end_ns)
        self._message_count += self._messages
        self._pieces = []
        self._size = 0
        self._messages = 0
        self._index = {}
        # One write: a file cut short mid-chunk has a torn chunk, never a chunk without
        # the indexes the summary would point at.
        self._out(chunk + indexes)


def _record(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    data: bytes = builder.end()  # type: ignore[no-untyped-call]
    return data
