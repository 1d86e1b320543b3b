"""MCAP recorder: small zstd chunks, written out at least every ``flush_interval_ns``.

The Python ``mcap`` writer keeps the open chunk in memory until it exceeds ``chunk_size``;
a daemon killed by SIGKILL or a power cut would lose it. The recorder therefore closes the
chunk and hands the bytes to the OS whenever ``flush_interval_ns`` of host time has passed
since the last flush (the daemon calls :meth:`McapRecorder.maybe_flush` on every tick), and
optionally fsyncs them (power loss, not only a killed process). What a crash can lose is then
bounded by the flush interval; :mod:`cslam_hil.recording.reader` reads such a file back.

Channels are registered on first use, one per topic, with the JSON schema named in
:mod:`cslam_hil.recording.schemas`. ``log_time`` is host UTC nanoseconds when the data was
received or produced (the MCAP convention); ``publish_time`` the sensor's own time where
known, else the log time.
"""

from __future__ import annotations

import json
import os
import queue
import threading
from pathlib import Path
from typing import Any, Protocol

from mcap.writer import CompressionType, Writer

from cslam_hil import __version__
from cslam_hil.recording.schemas import SCHEMAS

__all__ = ["McapRecorder", "RecordMirror"]


class RecordMirror(Protocol):
    """Something that gets every record as it is written (the live view, recording/live.py)."""

    def write(
        self,
        topic: str,
        schema_name: str,
        data: bytes,
        log_time_ns: int,
        message_encoding: str = "json",
    ) -> None: ...


# One encoder for every record: json.dumps with non-default arguments builds a new
# JSONEncoder (and its C scanner) per call; the output is the same.
_ENCODE_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


class McapRecorder:
    """Writes one MCAP file; not thread-safe (the fusion loop is single-threaded)."""

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 256 * 1024,
        flush_interval_ns: int = 500_000_000,
        compression: str = "zstd",
        fsync: bool = False,
        metadata: dict[str, str] | None = None,
        threaded: bool = False,
        mirror: RecordMirror | None = None,
    ) -> None:
        if flush_interval_ns <= 0:
            raise ValueError("flush_interval_ns must be > 0")
        if compression not in ("zstd", "lz4", "none"):
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        self.path = Path(path)
        self._file = self.path.open("wb")
        self._writer = Writer(
            self._file,
            chunk_size=chunk_size,
            compression={
                "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE,
            }[compression],
        )
        self._writer.start(profile="", library=f"cslam-hil {__version__}")
        if metadata:
            self._writer.add_metadata("cslam", dict(metadata))
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._flush_interval_ns = flush_interval_ns
        self._last_flush_ns: int | None = None
        self._fsync = fsync
        self.messages_written = 0
        self.flushes = 0
        self._closed = False
        # Threaded: chunk building, compression and file writes happen in a writer thread,
        # so a flush (zstd over a whole chunk) never stalls the fusion loop. Messages are
        # handed over already encoded, in order; only what sits in the queue at a crash
        # (microseconds' worth) is added to what a crash can lose.
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue[tuple[int, int, bytes, int, int] | str] | None = None
        self._thread: threading.Thread | None = None
        self.write_errors: list[str] = []
        # The live view gets each record's bytes too (one encoding, two sinks).
        self.mirror = mirror
        if threaded:
            self._queue = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._drain, name="mcap-writer", daemon=True)
            self._thread.start()

    def _drain(self) -> None:
        assert self._queue is not None
        while True:
            item = self._queue.get()
            try:
                with self._lock:
                    if item == "flush":
                        self._flush_now()
                    elif item == "stop":
                        return
                    elif isinstance(item, tuple):
                        cid, log_ns, data, pub_ns, seq = item
                        self._writer.add_message(
                            channel_id=cid,
                            log_time=log_ns,
                            data=data,
                            publish_time=pub_ns,
                            sequence=seq,
                        )
            except Exception as exc:
                self.write_errors.append(f"{type(exc).__name__}: {exc}")

    def channel(
        self,
        topic: str,
        schema_name: str,
        metadata: dict[str, str] | None = None,
        message_encoding: str = "json",
    ) -> int:
        """The channel id of ``topic``, registering it (and its schema) on first use.

        ``schema_name`` "" registers a schemaless channel (for binary ``message_encoding``s
        of our own, like the raw sensor bytes).
        """
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        with self._lock:
            return self._register(topic, schema_name, metadata, message_encoding)

    def _register(
        self,
        topic: str,
        schema_name: str,
        metadata: dict[str, str] | None,
        message_encoding: str,
    ) -> int:
        sid = self._schemas.get(schema_name, 0 if not schema_name else None)
        if sid is None:
            schema = SCHEMAS.get(schema_name)
            if schema is None:
                raise ValueError(f"unknown schema {schema_name!r}")
            sid = self._writer.register_schema(
                name=schema_name,
                encoding="jsonschema",
                data=json.dumps(schema, separators=(",", ":")).encode(),
            )
            self._schemas[schema_name] = sid
        cid = self._writer.register_channel(
            topic=topic, message_encoding=message_encoding, schema_id=sid, metadata=metadata or {}
        )
        self._channels[topic] = cid
        return cid

    def write(
        self,
        topic: str,
        schema_name: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
        message_encoding: str = "json",
    ) -> None:
        """Add one message; ``sequence`` defaults to a per-channel counter."""
        cid = self._channels.get(topic)
        if cid is None:
            cid = self.channel(topic, schema_name, message_encoding=message_encoding)
        if sequence is None:
            sequence = self._sequence.get(cid, 0)
            self._sequence[cid] = sequence + 1
        pub = log_time_ns if publish_time_ns is None else publish_time_ns
        if self._queue is not None:
            self._queue.put((cid, log_time_ns, data, pub, sequence & 0xFFFFFFFF))
        else:
            self._writer.add_message(
                channel_id=cid,
                log_time=log_time_ns,
                data=data,
                publish_time=pub,
                sequence=sequence & 0xFFFFFFFF,
            )
        self.messages_written += 1
        if self.mirror is not None:
            self.mirror.write(topic, schema_name, data, log_time_ns, message_encoding)

    def write_json(
        self,
        topic: str,
        schema_name: str,
        obj: Any,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        data = _ENCODE_JSON(obj).encode()
        self.write(topic, schema_name, data, log_time_ns, publish_time_ns, sequence)

    def maybe_flush(self, now_mono_ns: int) -> bool:
        """Flush when the interval has passed since the last flush; True if it flushed."""
        if self._last_flush_ns is None:
            self._last_flush_ns = now_mono_ns
            return False
        if now_mono_ns - self._last_flush_ns < self._flush_interval_ns:
            return False
        self.flush()
        self._last_flush_ns = now_mono_ns
        return True

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (and the disk with fsync)."""
        if self._queue is not None:
            self._queue.put("flush")
        else:
            self._flush_now()

    def _flush_now(self) -> None:
        self._writer.flush()  # type: ignore[no-untyped-call]
        if self._fsync:
            os.fsync(self._file.fileno())
        self.flushes += 1

    def close(self) -> None:
        """Write the summary and footer; the file is then a complete, indexed MCAP."""
        if self._closed:
            return
        self._closed = True
        if self._queue is not None and self._thread is not None:
            self._queue.put("stop")
            self._thread.join()
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._file.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
