"""MCAP recorder: small zstd chunks, written out at least every ``flush_interval_ns``.

The file is written chunk by chunk (mcap_file.py), the open chunk kept in memory until it
exceeds ``chunk_size``; a daemon killed by SIGKILL or a power cut would lose it. The
recorder therefore closes the chunk and hands the bytes to the OS whenever
``flush_interval_ns`` of host time has passed since the last flush (the daemon calls
:meth:`McapRecorder.maybe_flush` on every tick), and optionally fsyncs them (power loss,
not only a killed process). What a crash can lose is then bounded by the flush interval;
:mod:`cslam_hil.recording.reader` reads such a file back.

With ``keep_going`` (the boat daemon), a failed write (a full disk, an unplugged USB stick,
EIO) never leaves the recorder: the file is closed where it broke (readable up to its last
flush, like a crashed one), what comes next is counted as lost, and
:meth:`McapRecorder.maybe_flush` tries every ``retry_interval_ns`` to go on in a new
segment, ``<name>.<n>.mcap``, first in the same directory, then in ``spill_directory``. The
daemon keeps navigating meanwhile; the fault is in :meth:`McapRecorder.status`, which
``/health`` carries once a segment is open again. Without it (offline tools: a replay, the
demo) the OSError is raised, as a tool that cannot write its output must say so.

Channels are registered on first use, one per topic, with the JSON schema named in
:mod:`cslam_hil.recording.schemas`. ``log_time`` is host UTC nanoseconds when the data was
received or produced (the MCAP convention); ``publish_time`` the sensor's own time where
known, else the log time.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import shutil
import threading
from pathlib import Path
from typing import Any, Protocol

from cslam_hil import __version__
from cslam_hil.recording.mcap_file import COMPRESSIONS, McapFileWriter
from cslam_hil.recording.schemas import channel_schema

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
        keep_going: bool = False,
        spill_directory: str | Path | None = None,
        retry_interval_ns: int = 2_000_000_000,
        mirror: RecordMirror | None = None,
    ) -> None:
        if flush_interval_ns <= 0:
            raise ValueError("flush_interval_ns must be > 0")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        self.path = Path(path)
        self._chunk_size = chunk_size
        self._compression = compression
        self._metadata = dict(metadata or {})
        self._spill_directory = Path(spill_directory) if spill_directory else None
        self._retry_interval_ns = retry_interval_ns
        self._keep_going = keep_going
        self.segments: list[Path] = []  # every file this recording wrote, in order
        self.fault: str | None = None  # why writing stopped; None while recording
        self.faults = 0  # write failures so far
        self.lost_messages = 0  # dropped while failed, plus the unflushed chunk (at most)
        self._unflushed = 0
        self._retry_at_ns: int | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        try:
            self._open(self.path)
        except OSError as exc:
            if not self.segments:
                raise  # the file cannot even be created: a configuration error
            self._failed(exc)  # created on a full disk: navigate on, record when it can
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

    def _open(self, path: Path) -> None:
        """Start a file (the first, or a segment after a failure) with the header and the
        metadata; channels and schemas are registered again on first use."""
        self._file = path.open("wb")
        self.path = path
        self.segments.append(path)
        self._writer = McapFileWriter(
            self._file, chunk_size=self._chunk_size, compression=self._compression
        )
        self._writer.start(profile="", library=f"cslam-hil {__version__}")
        if self._metadata:
            self._writer.add_metadata("cslam", dict(self._metadata))
        self._schemas = {}
        self._channels = {}

    def _failed(self, exc: OSError) -> None:
        """Stop writing: close the file where it broke and count what is lost; raise
        ``exc`` again unless the recorder keeps going."""
        self.fault = exc.strerror or str(exc)
        self.faults += 1
        self.lost_messages += self._unflushed
        self._unflushed = 0
        self._retry_at_ns = None
        with contextlib.suppress(OSError):
            self._file.close()  # the buffered tail cannot be written; the fd is released
        if not self._keep_going:
            raise exc

    def _resume(self) -> bool:
        """Open the next segment where there is room; True when recording again."""
        n = len(self.segments) + 1
        first = self.segments[0]
        stem = first.stem
        directories = [first.parent]
        if self._spill_directory is not None:
            directories.append(self._spill_directory)
        lost, fault = self.lost_messages, self.fault
        for directory in directories:
            path = directory / f"{stem}.{n}{first.suffix}"
            try:
                directory.mkdir(parents=True, exist_ok=True)
                if shutil.disk_usage(directory).free < 2 * self._chunk_size + (64 << 10):
                    continue  # would fail again at once
                self._metadata["segment"] = str(n)
                self._metadata["previous_segment"] = str(self.segments[-1])
                self._metadata["lost_before_segment"] = f"{lost} messages ({fault})"
                self._open(path)
                self._file.flush()
            except OSError:
                if self.segments[-1] == path:
                    self.segments.pop()
                    self.path = self.segments[-1]
                with contextlib.suppress(OSError):
                    self._file.close()
                with contextlib.suppress(OSError):
                    path.unlink()
                continue
            self.fault = None
            return True
        return False

    def status(self) -> dict[str, object]:
        """What ``/health`` says about the recording."""
        return {
            "state": "failed" if self.fault else "recording",
            "error": self.fault,
            "file": self.path.name,
            "segments": len(self.segments),
            "faults": self.faults,
            "lost_messages": self.lost_messages,
        }

    def _add(self, cid: int, log_ns: int, data: bytes, pub_ns: int, seq: int) -> None:
        if self.fault is not None:
            self.lost_messages += 1
            return
        self._unflushed += 1
        try:
            self._writer.add_message(cid, log_ns, data, pub_ns, seq)
        except OSError as exc:
            self._failed(exc)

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
                        self._add(*item)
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
            encoding, data = channel_schema(schema_name, message_encoding)
            sid = self._writer.register_schema(name=schema_name, encoding=encoding, data=data)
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
        if self.fault is not None:
            self.lost_messages += 1
            return
        cid = self._channels.get(topic)
        if cid is None:
            try:
                cid = self.channel(topic, schema_name, message_encoding=message_encoding)
            except OSError as exc:
                self._failed(exc)
                self.lost_messages += 1
                return
        if sequence is None:
            sequence = self._sequence.get(cid, 0)
            self._sequence[cid] = sequence + 1
        pub = log_time_ns if publish_time_ns is None else publish_time_ns
        if self._queue is not None:
            self._queue.put((cid, log_time_ns, data, pub, sequence & 0xFFFFFFFF))
        else:
            self._add(cid, log_time_ns, data, pub, sequence & 0xFFFFFFFF)
        self.messages_written += 1
        if self.mirror is not None:
            self.mirror.write(topic, schema_name, data, log_time_ns, message_encoding)

    def write_view(
        self,
        topic: str,
        schema_name: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """A Foxglove view, ``data`` encoded by recording/schemas.py (protobuf)."""
        self.write(
            topic, schema_name, data, log_time_ns, publish_time_ns, message_encoding="protobuf"
        )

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
        """Flush when the interval has passed since the last flush; True if it flushed.
        After a write failure: try to open the next segment every retry interval."""
        if self.fault is not None:
            if self._retry_at_ns is None:
                self._retry_at_ns = now_mono_ns + self._retry_interval_ns
            elif now_mono_ns >= self._retry_at_ns:
                with self._lock:
                    resumed = self._resume()
                self._retry_at_ns = None if resumed else now_mono_ns + self._retry_interval_ns
            return False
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
        if self.fault is not None:
            return
        try:
            self._writer.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        except OSError as exc:
            self._failed(exc)
            return
        self._unflushed = 0
        self.flushes += 1

    def close(self) -> None:
        """Write the summary and footer; the file is then a complete, indexed MCAP."""
        if self._closed:
            return
        self._closed = True
        if self._queue is not None and self._thread is not None:
            self._queue.put("stop")
            self._thread.join()
        if self.fault is not None:
            return  # closed where it broke
        try:
            self._writer.finish()
            self._file.close()
        except OSError as exc:
            self._failed(exc)

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
