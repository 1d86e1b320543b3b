"""The chunk writer's files read back with the official ``mcap`` readers, index and all."""

from __future__ import annotations

import io
import struct

import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex, Footer, Message, MessageIndex
from mcap.stream_reader import StreamReader

from cslam_hil.recording.mcap_file import McapFileWriter


def _write(compression: str, chunk_size: int) -> tuple[bytes, list[tuple[int, int, int, bytes]]]:
    """Three channels, log times out of order within and across chunks, metadata between
    chunks, a schemaless channel; returns the file and what was written (channel, log time,
    sequence, data) in write order."""
    out = io.BytesIO()
    w = McapFileWriter(out, chunk_size=chunk_size, compression=compression)
    w.start(profile="", library="test")
    w.add_metadata("cslam", {"vehicle": "boat 1"})
    sid = w.register_schema("cslam.Tick", "jsonschema", b'{"type": "object"}')
    a = w.register_channel("/a", "json", sid, {})
    b = w.register_channel("/raw/b", "cslam.raw", 0, {"k": "v"})
    written = []
    for i in range(300):
        cid = a if i % 3 else b
        log = 1_000_000_000 + i * 1_000_000 - (5_000_000 if i % 7 == 0 else 0)
        data = f'{{"i": {i}}}'.encode() * (1 + i % 5)
        w.add_message(cid, log, data, log + 1, i)
        written.append((cid, log, i, data))
        if i == 150:
            w.flush()
            w.add_metadata("late", {"x": "1"})
            c = w.register_channel("/c", "json", sid, {})
        if i > 150 and i % 10 == 0:
            w.add_message(c, log, b"{}", log, 0)
            written.append((c, log, 0, b"{}"))
    w.finish()
    return out.getvalue(), written


@pytest.mark.parametrize(("compression", "chunk_size"), [("zstd", 2048), ("none", 1 << 20)])
def test_files_read_back_whole_and_indexed(compression: str, chunk_size: int) -> None:
    data, written = _write(compression, chunk_size)
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary is not None
    assert summary.statistics is not None
    stats = summary.statistics
    assert stats.message_count == len(written)
    assert stats.channel_count == 3
    assert stats.schema_count == 1
    assert stats.metadata_count == 2
    assert stats.chunk_count == len(summary.chunk_indexes) >= (2 if chunk_size > 4096 else 8)
    assert stats.message_start_time == min(w[1] for w in written)
    assert stats.message_end_time == max(w[1] for w in written)
    counts = {cid: sum(1 for w in written if w[0] == cid) for cid in (1, 2, 3)}
    assert dict(stats.channel_message_counts) == counts
    assert {c.topic for c in summary.channels.values()} == {"/a", "/raw/b", "/c"}
    assert summary.channels[2].schema_id == 0
    assert summary.channels[2].metadata == {"k": "v"}
    assert [m.name for m in reader.iter_metadata()] == ["cslam", "late"]
    # The indexed reader (chunk indexes), in log-time order and in file order.
    got = [(m.channel_id, m.log_time, m.sequence, m.data) for _, _, m in reader.iter_messages()]
    assert sorted(got) == sorted(written)
    assert [w[1] for w in got] == sorted(w[1] for w in written)
    in_file = [
        (m.channel_id, m.log_time, m.sequence, m.data)
        for _, _, m in reader.iter_messages(log_time_order=False)
    ]
    assert in_file == written
    # The stream reader checks every CRC (chunks and the summary's) on its way.
    streamed = list(StreamReader(io.BytesIO(data), validate_crcs=True).records)
    assert sum(1 for r in streamed if isinstance(r, Message)) == len(written)
    assert isinstance(streamed[-1], Footer)
    assert streamed[-1].summary_crc != 0


def test_message_indexes_point_at_their_messages() -> None:
    data, _ = _write("zstd", 2048)
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary is not None
    records = list(StreamReader(io.BytesIO(data), skip_magic=False).records)
    indexes = [r for r in records if isinstance(r, MessageIndex)]
    checked = 0
    for ci in summary.chunk_indexes:
        assert isinstance(ci, ChunkIndex)
        chunk = Chunk.read(_content(data, ci.chunk_start_offset))
        raw = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
        assert len(raw) == ci.uncompressed_size
        assert len(chunk.data) == ci.compressed_size
        for cid, offset in ci.message_index_offsets.items():
            index = MessageIndex.read(_content(data, offset))
            assert index.channel_id == cid
            for log_time, at in index.records:
                opcode, _length, channel, _seq, log = struct.unpack_from("<BQHIQ", raw, at)
                assert (opcode, channel, log) == (5, cid, log_time)
                checked += 1
    assert checked == sum(len(i.records) for i in indexes) > 300


def _content(data: bytes, offset: int) -> ReadDataStream:
    """A reader positioned at the content of the record at ``offset``."""
    length = struct.unpack_from("<Q", data, offset + 1)[0]
    return ReadDataStream(io.BytesIO(data[offset + 9 : offset + 9 + length]))
