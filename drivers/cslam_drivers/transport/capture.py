"""Recorded byte streams: chunks of bytes with the time each one arrived.

A :class:`Capture` is what an emulator replays and what ``decode`` parses: the sensor's
bytes, in order, cut where the recording cut them (a datagram, a TCP segment, a read()), each
with its arrival offset from the first. Captures without timing (a plain log of bytes) get
offsets synthesized from a line rate, as a serial line at that baud rate would deliver them.
"""

from __future__ import annotations

import random
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

__all__ = ["Capture", "CaptureChunk", "SkippedPart"]

BITS_PER_BYTE_8N1 = 10  # start bit + 8 data bits + stop bit


@dataclass(frozen=True, slots=True)
class CaptureChunk:
    """Bytes that arrived together, ``offset_ns`` after the capture's first chunk."""

    offset_ns: int
    data: bytes


@dataclass(frozen=True, slots=True)
class SkippedPart:
    """Parts of a capture file its loader could not read and stepped over: ``count`` of
    them for ``reason``, ``bytes`` long in all (0 where the file's structure has no
    bytes to speak of, as for JSON entries)."""

    reason: str
    count: int
    bytes: int = 0

    def __str__(self) -> str:
        size = f" ({self.bytes} bytes)" if self.bytes else ""
        return f"skipped {self.count} x {self.reason}{size}"


def count_skipped(into: list[SkippedPart] | None, reason: str, nbytes: int = 0) -> None:
    """Add one skipped part for ``reason`` to ``into`` (merged with the same reason)."""
    if into is None:
        return
    for i, part in enumerate(into):
        if part.reason == reason:
            into[i] = SkippedPart(reason, part.count + 1, part.bytes + nbytes)
            return
    into.append(SkippedPart(reason, 1, nbytes))


@dataclass(frozen=True, slots=True)
class Capture:
    """A recorded stream: its chunks in arrival order, and what their boundaries mean.

    ``timed`` says the offsets were recorded (else synthesized from a line rate);
    ``datagrams`` says each chunk is one packet that must be delivered whole (UDP sensors);
    ``start_utc_ns`` is the host UTC time of the first chunk when the recording has it;
    ``skipped`` what the loader had to step over in the file (the chunks are the rest).
    """

    chunks: tuple[CaptureChunk, ...]
    timed: bool
    datagrams: bool = False
    start_utc_ns: int | None = None
    skipped: tuple[SkippedPart, ...] = ()

    def __post_init__(self) -> None:
        previous = 0
        for chunk in self.chunks:
            if chunk.offset_ns < previous:
                raise ValueError("capture offsets must not decrease")
            previous = chunk.offset_ns

    def __iter__(self) -> Iterator[CaptureChunk]:
        return iter(self.chunks)

    def __len__(self) -> int:
        return len(self.chunks)

    @property
    def total_bytes(self) -> int:
        return sum(len(c.data) for c in self.chunks)

    @property
    def duration_ns(self) -> int:
        return self.chunks[-1].offset_ns if self.chunks else 0

    def data(self) -> bytes:
        """All bytes, concatenated."""
        return b"".join(c.data for c in self.chunks)

    @classmethod
    def from_timed(
        cls,
        chunks: Iterable[tuple[int, bytes]],
        *,
        datagrams: bool = False,
        utc: bool = False,
        skipped: Iterable[SkippedPart] = (),
    ) -> Capture:
        """From (time_ns, data) pairs; with ``utc`` the times are UTC and the start is kept.

        Times that go backwards (a host clock stepped during the recording) are held at the
        previous time rather than reordering the bytes.
        """
        out: list[CaptureChunk] = []
        start: int | None = None
        last = 0
        for time_ns, data in chunks:
            if start is None:
                start = time_ns
            offset = max(last, time_ns - start)
            out.append(CaptureChunk(offset, bytes(data)))
            last = offset
        return cls(
            tuple(out),
            timed=True,
            datagrams=datagrams,
            start_utc_ns=start if utc else None,
            skipped=tuple(skipped),
        )

    @classmethod
    def from_bytes(
        cls,
        data: bytes,
        *,
        chunk_size: int = 256,
        baud: int = 115200,
        split_after: bytes | None = None,
    ) -> Capture:
        """An untimed stream: cut every ``chunk_size`` bytes (or after each ``split_after``
        delimiter, e.g. ``b"\\n"`` so each NMEA sentence is one chunk), each chunk offset by the
        time an 8N1 line at ``baud`` takes to deliver the bytes before its end."""
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0, got {chunk_size}")
        if baud <= 0:
            raise ValueError(f"baud must be > 0, got {baud}")
        pieces: list[bytes] = []
        if split_after:
            start = 0
            while start < len(data):
                end = data.find(split_after, start)
                end = len(data) if end < 0 else end + len(split_after)
                # Very long runs without a delimiter (binary data) are still cut to size.
                while end - start > chunk_size * 16:
                    pieces.append(data[start : start + chunk_size])
                    start += chunk_size
                pieces.append(data[start:end])
                start = end
        else:
            pieces = [data[i : i + chunk_size] for i in range(0, len(data), chunk_size)]
        ns_per_byte = BITS_PER_BYTE_8N1 * 1_000_000_000 / baud
        out: list[CaptureChunk] = []
        sent = 0
        for piece in pieces:
            sent += len(piece)
            out.append(CaptureChunk(round((sent - len(pieces[0])) * ns_per_byte), piece))
        return cls(tuple(out), timed=False)

    def rechunked(self, rng: random.Random, max_size: int = 64) -> Capture:
        """The same bytes cut at random boundaries (1..``max_size`` bytes per chunk).

        Pieces of a chunk share its offset, so the timing is kept. Used to check that
        decoders do not depend on where reads split the stream; not for datagram captures,
        whose boundaries carry meaning.
        """
        if max_size <= 0:
            raise ValueError(f"max_size must be > 0, got {max_size}")
        out: list[CaptureChunk] = []
        for chunk in self.chunks:
            i = 0
            while i < len(chunk.data):
                n = rng.randint(1, max_size)
                out.append(CaptureChunk(chunk.offset_ns, chunk.data[i : i + n]))
                i += n
        return Capture(tuple(out), self.timed, self.datagrams, self.start_utc_ns, self.skipped)
