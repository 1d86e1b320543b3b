"""A sensor source: a byte stream, a decoder and a clock, producing stamped messages.

The one way bytes become messages, for ``cslam-hil decode`` and for the boat daemon alike.

The source reads a chunk, stamps it with the injected clock the moment ``read()`` returns,
feeds it to the decoder and hands out both: the raw chunk with its stamp (the recorder
writes it to the MCAP raw channel, so a replay feeding the same chunks to the same decoder
is exact) and the messages it completed, with ``sensor`` set to the source's name. The same
source reads a serial port, a socket, a pty fed by an emulator or a file.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import AsyncGenerator, AsyncIterator
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from cslam_drivers.clock import Clock
from cslam_drivers.framing import StreamDecoder
from cslam_drivers.transport.base import ByteStream, TransportClosedError
from cslam_hil.messages import Message, Stamp

__all__ = ["BatchDecoder", "RawChunk", "SensorSource", "SourceBatch", "SourceHealth"]


@dataclass(frozen=True, slots=True)
class RawChunk:
    """Bytes exactly as one ``read()`` returned them, stamped on arrival."""

    sensor: str
    stamp: Stamp
    data: bytes


@dataclass(frozen=True, slots=True)
class SourceBatch:
    """One read: its raw chunk (None for the end-of-stream flush) and what it completed."""

    raw: RawChunk | None
    messages: tuple[Message, ...]


@dataclass(frozen=True, slots=True)
class SourceHealth:
    """A snapshot of a source's counters, for health reports and the status display."""

    sensor: str
    connected: bool
    message_rate_hz: float  # messages per second over the last ``rate_window_s``
    last_message_age_ns: int | None  # now minus the last message's arrival; None before one
    messages: int
    bytes_in: int
    frames: int
    parse_errors: int
    resyncs: int
    skipped_bytes: int
    reconnects: int
    disconnects: int
    dropped_chunks: int
    error_kinds: dict[str, int] = field(default_factory=dict)


@runtime_checkable
class BatchDecoder(StreamDecoder, Protocol):
    """A decoder that can also give a read's frames as one columnar message (a high-rate
    IMU's :class:`~cslam_hil.messages.ImuBatch`), instead of a message per frame."""

    def feed_batch(self, data: bytes, stamp: Stamp) -> Message: ...


class SensorSource:
    """One sensor's bytes -> raw chunks -> messages, with its health.

    Reads ``transport``, stamps each chunk with ``clock`` the moment ``read()`` returned,
    decodes it with ``decoder``. ``async for batch in source.batches()`` yields every read;
    ``source.messages()`` only the messages. Iteration ends when a finite transport ends
    (after the decoder's flush) or when ``close()`` is called. The boat daemon reads with
    :meth:`read_chunk` and its core decodes with :meth:`decode` (a replay decodes recorded
    chunks the same way, without a transport).

    ``label``: set each message's ``sensor`` to ``name`` (a copy of each message; the boat's
    core carries the name beside the messages instead). ``columnar``: a decoder that can
    give a read's frames as one batch message (:class:`BatchDecoder`) does.
    """

    def __init__(
        self,
        name: str,
        transport: ByteStream | None,
        decoder: StreamDecoder,
        clock: Clock | None,
        *,
        rate_window_s: float = 5.0,
        label: bool = True,
        columnar: bool = False,
    ) -> None:
        if not name:
            raise ValueError("a source needs a name (it becomes each message's sensor)")
        if not rate_window_s > 0.0:
            raise ValueError(f"rate_window_s must be > 0, got {rate_window_s}")
        self.name = name
        self.transport = transport
        self.decoder = decoder
        self.clock = clock
        self.label = label
        self.rate_window_ns = int(rate_window_s * 1e9)
        self.message_count = 0
        self._feed_batch = (
            decoder.feed_batch if columnar and isinstance(decoder, BatchDecoder) else None
        )
        # (arrival mono ns, messages) of the reads that completed messages, in the window.
        self._recent: collections.deque[tuple[int, int]] = collections.deque()
        self._recent_messages = 0
        self._last_mono_ns: int | None = None

    def decode(self, data: bytes, stamp: Stamp) -> list[Message]:
        """One chunk through the decoder: the messages it completed."""
        fb = self._feed_batch
        messages = [fb(data, stamp)] if fb is not None else self.decoder.feed(data, stamp)
        return self._counted(messages, stamp)

    def flush(self, stamp: Stamp | None = None) -> list[Message]:
        """What the decoder still holds (a last line without terminator), stamped ``stamp``
        (None: the clock's now), when a live stream is stopped or a capture ends; a finite
        stream flushes by itself at its end."""
        return self._counted(self.decoder.flush(stamp or self._clock().now()), None)

    async def read_chunk(self) -> RawChunk | None:
        """The next read, stamped; empty data when a finite stream ended, None when the
        transport was closed."""
        if self.transport is None:
            raise ValueError(f"source {self.name!r} has no transport")
        try:
            data = await self.transport.read()
        except TransportClosedError:
            return None
        return RawChunk(self.name, self._clock().now(), data)

    async def batches(self) -> AsyncGenerator[SourceBatch, None]:
        while True:
            chunk = await self.read_chunk()
            if chunk is None:
                return
            if not chunk.data:  # a finite stream ended
                flushed = self._counted(self.decoder.flush(chunk.stamp), None)
                if flushed:
                    yield SourceBatch(None, tuple(flushed))
                return
            yield SourceBatch(chunk, tuple(self.decode(chunk.data, chunk.stamp)))

    async def messages(self) -> AsyncIterator[Message]:
        async for batch in self.batches():
            for message in batch.messages:
                yield message

    async def close(self) -> None:
        if self.transport is not None:
            await self.transport.close()

    def health(self) -> SourceHealth:
        now = self._clock().now().host_mono_ns
        self._trim(now)
        recent = self._recent
        rate = 0.0
        if self._recent_messages >= 2 and recent[-1][0] > recent[0][0]:
            rate = (self._recent_messages - 1) * 1e9 / (recent[-1][0] - recent[0][0])
        d = self.decoder.stats
        t = self.transport.stats if self.transport is not None else None
        return SourceHealth(
            sensor=self.name,
            connected=t.connected if t is not None else False,
            message_rate_hz=rate,
            last_message_age_ns=None if self._last_mono_ns is None else now - self._last_mono_ns,
            messages=self.message_count,
            bytes_in=t.bytes_in if t is not None else d.bytes_in,
            frames=d.frames,
            parse_errors=d.errors,
            resyncs=d.resyncs,
            skipped_bytes=d.skipped_bytes,
            reconnects=t.reconnects if t is not None else 0,
            disconnects=t.disconnects if t is not None else 0,
            dropped_chunks=t.dropped_chunks if t is not None else 0,
            error_kinds=dict(d.error_kinds),
        )

    # --- internals -------------------------------------------------------------------------

    def _clock(self) -> Clock:
        if self.clock is None:
            raise ValueError(f"source {self.name!r} has no clock")
        return self.clock

    def _counted(self, messages: list[Message], stamp: Stamp | None) -> list[Message]:
        if not messages:
            return messages
        if self.label:
            messages = [dataclasses.replace(m, sensor=self.name) for m in messages]
        # Messages carry the stamp of the read that completed them (a flush: the last's).
        arrival = stamp.host_mono_ns if stamp is not None else messages[-1].host_mono_ns
        self._recent.append((arrival, len(messages)))
        self._recent_messages += len(messages)
        self._last_mono_ns = arrival
        self.message_count += len(messages)
        if len(self._recent) > 1024:  # else trimmed when health() is asked
            self._trim(arrival)
        return messages

    def _trim(self, now_ns: int) -> None:
        horizon = now_ns - self.rate_window_ns
        recent = self._recent
        while recent and recent[0][0] < horizon:
            self._recent_messages -= recent.popleft()[1]
