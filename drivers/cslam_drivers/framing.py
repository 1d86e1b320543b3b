"""The contract between byte streams and protocol parsers.

A protocol module (``gps/protocol.py``, ``dvl/protocol.py``, ...) provides pure functions
``parse_*(frame: bytes, ...) -> message`` that raise :class:`ParseError` on bad input, and a
:class:`StreamDecoder`: an object fed arbitrary chunks of bytes (split anywhere: one byte at
a time or a whole file) that finds frame boundaries, resynchronizes after garbage and
returns the decoded messages. The decoder never raises on bad input; it counts.

Sources (``*/source.py``) read a byte stream (serial port, socket, pty, recorded file),
stamp each chunk on arrival and feed it to a decoder; the recorder keeps the raw chunks with
their stamps, so a replay feeding the same chunks to the same decoder is exact.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from cslam_hil.messages import Message, Stamp

__all__ = ["DecoderStats", "ParseError", "Resyncing", "StreamDecoder", "intact_frame_inside"]


class ParseError(ValueError):
    """A frame that is not valid for its protocol (bad checksum, length, field)."""


@dataclass(slots=True)
class DecoderStats:
    """Counters of one decoder; monotonically increasing."""

    bytes_in: int = 0  # all bytes fed
    frames: int = 0  # frames decoded into messages
    errors: int = 0  # framed but rejected (checksum, length, field errors)
    resyncs: int = 0  # times the decoder discarded bytes to find the next frame start
    skipped_bytes: int = 0  # bytes discarded while resynchronizing
    error_kinds: dict[str, int] = field(default_factory=dict)  # error counts by reason

    def count_error(self, reason: str) -> None:
        self.errors += 1
        self.error_kinds[reason] = self.error_kinds.get(reason, 0) + 1


class StreamDecoder(Protocol):
    """Turns a byte stream into messages, whatever the chunking."""

    stats: DecoderStats

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        """Decode what ``data`` completes; ``stamp`` is when ``data`` arrived.

        Messages completed by this chunk carry this stamp. Partial frames are kept for the
        next call. Bad frames are counted in ``stats`` and skipped, never raised.
        """
        ...

    def flush(self, stamp: Stamp) -> list[Message]:
        """End of stream: decode what a terminator-less protocol still holds, drop the rest."""
        ...


class Resyncing:
    """What the decoders that search for frame starts share: their ``stats`` and the runs
    of bytes they discard to find the next frame.

    One run of discarded bytes is one resync, however the chunks split it; the run ends
    when a frame is taken (``_garbage = False``; a frame rejected after it was framed ends
    the run too, so the bytes skipped after it start a new one).
    """

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._garbage = False  # inside a run of discarded bytes

    def _skip(self, n: int) -> None:
        """Discard ``n`` bytes (nothing if ``n <= 0``)."""
        if n <= 0:
            return
        if not self._garbage:
            self.stats.resyncs += 1
            self._garbage = True
        self.stats.skipped_bytes += n


def intact_frame_inside(
    buf: bytearray,
    pos: int,
    end: int,
    sync: bytes,
    intact_at: Callable[[bytearray, int, int], bool],
) -> bool:
    """Whether an intact frame (``intact_at(buf, j, end)``: its checksum holds and it ends by
    ``end``) starts at a ``sync`` after ``pos`` and before ``end``. A candidate header at
    ``pos`` whose claimed span (or the part of it that arrived) holds one is not a frame:
    its length field was noise, and waiting for it would hold the intact frame back."""
    end = min(end, len(buf))
    j = buf.find(sync, pos + 1, end)
    while j >= 0:
        if intact_at(buf, j, end):
            return True
        j = buf.find(sync, j + 1, end)
    return False
