"""Reads cslam-hil MCAP files back, recovering what a crash or damage left.

A file closed by the recorder has a summary and is read with the ``mcap`` indexed reader.
A file cut short (the daemon was killed, the power failed) has no footer, and a damaged one
(a flipped bit, zeros over a stretch) fails the indexed read: either is then scanned record
by record (:mod:`cslam_hil.recording.salvage`), every intact chunk is kept, and
:class:`ReadReport` says what was skipped and why.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from cslam_hil.recording.salvage import SalvageReport, salvage_records
from cslam_hil.recording.view_decoder import decode_record

__all__ = ["ReadReport", "RecordedMessage", "read_messages", "read_metadata"]


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    message_encoding: str = "json"
    schema: Schema | None = None

    def json(self) -> Any:
        """A JSON record's document (our ``cslam.*`` records)."""
        return json.loads(self.data)

    def decoded(self) -> Any:
        """The message, JSON or protobuf (the Foxglove views): see view_decoder.py."""
        return decode_record(self.schema, self.message_encoding, self.data)


@dataclass(frozen=True, slots=True)
class ReadReport:
    complete: bool  # the file had its summary and footer, and nothing was skipped
    error: str | None  # what was skipped, in one line, for a recovered file (None: nothing)
    messages: int
    skipped: tuple[str, ...] = ()
    """Every stretch of the file that yielded nothing: offset, length, reason."""
    unknown_channel_messages: int = 0
    """Messages dropped because their channel's definition was in a lost chunk."""


def read_messages(
    path: str | Path, topics: Iterable[str] | None = None
) -> tuple[list[RecordedMessage], ReadReport]:
    """Every message of ``path`` (optionally only ``topics``) in file order."""
    wanted = None if topics is None else set(topics)
    try:
        with Path(path).open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise McapError("no summary")
            out = [
                RecordedMessage(
                    channel.topic,
                    schema.name if schema is not None else "",
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    message.data,
                    channel.message_encoding,
                    schema,
                )
                for schema, channel, message in reader.iter_messages(log_time_order=False)
                if wanted is None or channel.topic in wanted
            ]
            # The indexed read trusts the message indexes: where they were damaged it
            # silently yields fewer messages. The statistics say how many there were.
            counts = summary.statistics.channel_message_counts
            expected = sum(
                n
                for cid, n in counts.items()
                if wanted is None or summary.channels[cid].topic in wanted
            )
            if len(out) != expected:
                raise McapError(f"{len(out)} messages indexed, {expected} recorded")
        return out, ReadReport(complete=True, error=None, messages=len(out))
    except Exception:
        pass
    return _scan(Path(path), wanted)


def _scan(path: Path, wanted: set[str] | None) -> tuple[list[RecordedMessage], ReadReport]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str, Schema | None]] = {}
    out: list[RecordedMessage] = []
    report = SalvageReport()
    unknown = 0
    for record in salvage_records(path, report):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            schema = schemas.get(record.schema_id)
            channels[record.id] = (record.topic, record.message_encoding, schema)
        elif isinstance(record, Message):
            known = channels.get(record.channel_id)
            if known is None:
                unknown += 1
                continue
            topic, encoding, schema = known
            if wanted is None or topic in wanted:
                out.append(
                    RecordedMessage(
                        topic,
                        schema.name if schema is not None else "",
                        record.log_time,
                        record.publish_time,
                        record.sequence,
                        record.data,
                        encoding,
                        schema,
                    )
                )
    skipped = tuple(str(s) for s in report.skipped)
    error = None
    if skipped:
        error = f"skipped {len(skipped)} damaged or missing stretch(es): " + "; ".join(skipped[:3])
        if len(skipped) > 3:
            error += f"; and {len(skipped) - 3} more"
    if unknown:
        error = (error + "; " if error else "") + (
            f"{unknown} messages of channels defined in a lost chunk"
        )
    return out, ReadReport(
        complete=False,
        error=error,
        messages=len(out),
        skipped=skipped,
        unknown_channel_messages=unknown,
    )


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Metadata records by name (a linear scan: works on recovered files too)."""
    out: dict[str, dict[str, str]] = {}
    with Path(path).open("rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Metadata):
                    out[record.name] = dict(record.metadata)
        except Exception:
            pass
    return out
