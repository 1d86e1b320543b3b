"""A sensor source: a byte stream, a decoder and a clock, producing stamped messages.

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

from cslam_drivers.clock import Clock
from cslam_drivers.framing import StreamDecoder
from cslam_drivers.transport.base import ByteStream, TransportClosedError
from cslam_hil.messages import Message, Stamp

__all__ = ["RawChunk", "SensorSource", "SourceBatch", "SourceHealth"]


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


class SensorSource:
    """Reads ``transport``, decodes with ``decoder``, stamps with ``clock``.

    ``async for batch in source.batches()`` yields every read; ``source.messages()`` only the
    messages. Iteration ends when a finite transport ends (after the decoder's flush) or when
    ``close()`` is called.
    """

    def __init__(
        self,
        name: str,
        transport: ByteStream,
        decoder: StreamDecoder,
        clock: Clock,
        *,
        rate_window_s: float = 5.0,
    ) -> None:
        if not name:
            raise ValueError("a source needs a name (it becomes each message's sensor)")
        if not rate_window_s > 0.0:
            raise ValueError(f"rate_window_s must be > 0, got {rate_window_s}")
        self.name = name
        self.transport = transport
        self.decoder = decoder
        self.clock = clock
        self.rate_window_ns = int(rate_window_s * 1e9)
        self.message_count = 0
        self._recent: collections.deque[int] = collections.deque()  # arrival mono ns
        self._last_mono_ns: int | None = None

    def _stamped(self, messages: list[Message]) -> tuple[Message, ...]:
        if not messages:
            return ()
        out = tuple(dataclasses.replace(m, sensor=self.name) for m in messages)
        for m in out:
            self._recent.append(m.host_mono_ns)
            self._last_mono_ns = m.host_mono_ns
        self.message_count += len(out)
        self._trim(out[-1].host_mono_ns)
        return out

    def _trim(self, now_ns: int) -> None:
        horizon = now_ns - self.rate_window_ns
        while self._recent and self._recent[0] < horizon:
            self._recent.popleft()

    async def batches(self) -> AsyncGenerator[SourceBatch, None]:
        while True:
            try:
                data = await self.transport.read()
            except TransportClosedError:
                return
            stamp = self.clock.now()
            if not data:  # a finite stream ended
                flushed = self._stamped(self.decoder.flush(stamp))
                if flushed:
                    yield SourceBatch(None, flushed)
                return
            messages = self._stamped(self.decoder.feed(data, stamp))
            yield SourceBatch(RawChunk(self.name, stamp, data), messages)

    async def messages(self) -> AsyncIterator[Message]:
        async for batch in self.batches():
            for message in batch.messages:
                yield message

    def flush(self) -> tuple[Message, ...]:
        """What the decoder still holds (a last line without terminator), when a live stream
        is stopped; a finite stream flushes by itself at its end."""
        return self._stamped(self.decoder.flush(self.clock.now()))

    async def close(self) -> None:
        await self.transport.close()

    def health(self) -> SourceHealth:
        now = self.clock.now().host_mono_ns
        self._trim(now)
        recent = self._recent
        rate = 0.0
        if len(recent) >= 2 and recent[-1] > recent[0]:
            rate = (len(recent) - 1) * 1e9 / (recent[-1] - recent[0])
        d = self.decoder.stats
        t = self.transport.stats
        return SourceHealth(
            sensor=self.name,
            connected=t.connected,
            message_rate_hz=rate,
            last_message_age_ns=None if self._last_mono_ns is None else now - self._last_mono_ns,
            messages=self.message_count,
            bytes_in=t.bytes_in,
            frames=d.frames,
            parse_errors=d.errors,
            resyncs=d.resyncs,
            skipped_bytes=d.skipped_bytes,
            reconnects=t.reconnects,
            disconnects=t.disconnects,
            dropped_chunks=t.dropped_chunks,
            error_kinds=dict(d.error_kinds),
        )
