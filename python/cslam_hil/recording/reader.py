"""Reads cslam-hil MCAP files back, recovering what a crash left.

A file closed by the recorder has a summary and is read with the ``mcap`` indexed reader. A
file cut short (the daemon was killed, the power failed) has no footer: it is then scanned
record by record with the ``mcap`` stream reader, every complete chunk is kept and the scan
stops at the first truncated or corrupt record. :class:`ReadReport` says which happened.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

__all__ = ["ReadReport", "RecordedMessage", "read_messages"]


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes

    def json(self) -> Any:
        return json.loads(self.data)


@dataclass(frozen=True, slots=True)
class ReadReport:
    complete: bool  # the file had its summary and footer
    error: str | None  # why the linear scan stopped early, for a recovered file
    messages: int


def read_messages(
    path: str | Path, topics: Iterable[str] | None = None
) -> tuple[list[RecordedMessage], ReadReport]:
    """Every message of ``path`` (optionally only ``topics``) in file order."""
    wanted = None if topics is None else set(topics)
    try:
        with Path(path).open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise McapError("no summary")
            out = [
                RecordedMessage(
                    channel.topic,
                    schema.name if schema is not None else "",
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    message.data,
                )
                for schema, channel, message in reader.iter_messages(log_time_order=False)
                if wanted is None or channel.topic in wanted
            ]
        return out, ReadReport(complete=True, error=None, messages=len(out))
    except Exception:
        pass
    return _scan(Path(path), wanted)


def _scan(path: Path, wanted: set[str] | None) -> tuple[list[RecordedMessage], ReadReport]:
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    out: list[RecordedMessage] = []
    error: str | None = None
    with path.open("rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
                elif isinstance(record, Message):
                    topic, schema_name = channels.get(record.channel_id, ("", ""))
                    if wanted is None or topic in wanted:
                        out.append(
                            RecordedMessage(
                                topic,
                                schema_name,
                                record.log_time,
                                record.publish_time,
                                record.sequence,
                                record.data,
                            )
                        )
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"
    return out, ReadReport(complete=False, error=error, messages=len(out))
