"""Rewrite a crashed or damaged MCAP file as a complete one, with its index and summary.

A recording cut short by SIGKILL or a power cut has no summary: the ``mcap`` package's
indexed reader (``make_reader(...).iter_messages()``), and the tools built on it, read
nothing of it, although every flushed chunk is intact. :func:`recover_mcap` reads what
:mod:`cslam_hil.recording.salvage` can (skipping damaged chunks and stretches) and writes
it again through the recorder's writer (mcap_file.py): the same schemas, channels,
metadata and messages (log time, publish time, sequence, bytes), in file order, chunked,
indexed and closed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema

from cslam_hil import __version__
from cslam_hil.recording.mcap_file import McapFileWriter
from cslam_hil.recording.salvage import SalvageReport, salvage_records

__all__ = ["RecoverReport", "recover_mcap"]


@dataclass(frozen=True, slots=True)
class RecoverReport:
    messages: int
    channels: int
    metadata: int
    unknown_channel_messages: int
    """Messages left out: their channel's definition was in a lost chunk."""
    salvage: SalvageReport


def recover_mcap(source: str | Path, target: str | Path) -> RecoverReport:
    """Write the readable content of ``source`` to ``target`` (a new file, written beside
    and renamed into place when complete, so an interrupted recovery leaves no half file).
    :class:`ValueError` when ``target`` is ``source``."""
    src, dst = Path(source), Path(target)
    if dst.exists() and dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: write the recovered file elsewhere (it is the source)")
    report = SalvageReport()
    tmp = dst.with_name(dst.name + ".partial")
    schema_ids: dict[int, int] = {}  # source id -> written id
    channel_ids: dict[int, int] = {}
    channels: dict[int, Channel] = {}
    messages = metadata = unknown = 0
    with tmp.open("wb") as f:
        writer = McapFileWriter(f, chunk_size=1 << 20, compression="zstd")
        writer.start(profile="", library=f"cslam-hil {__version__} (recovered)")
        for record in salvage_records(src, report):
            if isinstance(record, Schema):
                if record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(
                        record.name, record.encoding, record.data
                    )
            elif isinstance(record, Channel):
                channels.setdefault(record.id, record)
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
                metadata += 1
            elif isinstance(record, Message):
                out_id = channel_ids.get(record.channel_id)
                if out_id is None:
                    c = channels.get(record.channel_id)
                    if c is None or (c.schema_id != 0 and c.schema_id not in schema_ids):
                        unknown += 1
                        continue
                    out_id = channel_ids[record.channel_id] = writer.register_channel(
                        c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata
                    )
                writer.add_message(
                    out_id, record.log_time, record.data, record.publish_time, record.sequence
                )
                messages += 1
        writer.finish()
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, dst)
    report.unknown_channel_messages = unknown
    return RecoverReport(messages, len(channel_ids), metadata, unknown, report)
