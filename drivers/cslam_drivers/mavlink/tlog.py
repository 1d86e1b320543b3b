"""Telemetry logs (.tlog, .mavlink): each MAVLink frame after the host time it arrived.

A record is an 8-byte unsigned microsecond UNIX time followed by one raw MAVLink v1 or v2
frame (QGroundControl, MAVProxy: big-endian time). Some tools wrote the time little-endian;
the byte order is chosen once per file, as the one that gives a plausible date for the first
record. Writers that cut frames short (or logs with torn writes) break the "time + whole
frame" pattern; the reader then looks for the next place where a plausible time is followed
by a frame start, and hands over the bytes in between as they are, so the stream decoder
judges them (and counts them) like any other corrupt input.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from cslam_drivers.transport.capture import Capture

__all__ = ["TlogRecord", "TlogStats", "iter_tlog", "read_tlog_capture"]

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_MIN_PLAUSIBLE_US = 946_684_800_000_000  # 2000-01-01
_MAX_PLAUSIBLE_US = 4_102_444_800_000_000  # 2100-01-01
# Between consecutive records the host time may step back a little (clock slew) and may jump
# forward a lot (a paused logger), but not by more than this.
_MAX_BACKSTEP_US = 10_000_000
_MAX_FORWARD_US = 7 * 24 * 3600 * 1_000_000


@dataclass(frozen=True, slots=True)
class TlogRecord:
    """One record: host UTC microseconds and the bytes logged after it (normally one frame)."""

    time_us: int
    data: bytes


@dataclass(slots=True)
class TlogStats:
    records: int = 0
    resyncs: int = 0  # times the record pattern broke and the reader searched for the next
    trailing_bytes: int = 0  # bytes at the end too short for a record


def _frame_length(buf: bytes, i: int) -> int | None:
    """Length of the frame starting at ``buf[i]``, or None when it is no frame start."""
    if i + 3 > len(buf):
        return None
    magic = buf[i]
    if magic == MAGIC_V2:
        return 12 + buf[i + 1] + (13 if buf[i + 2] & 0x01 else 0)
    if magic == MAGIC_V1:
        return 8 + buf[i + 1]
    return None


class _Reader:
    def __init__(self, buf: bytes) -> None:
        self.buf = buf
        self.fmt = self._detect_order()
        self.stats = TlogStats()

    def _detect_order(self) -> str:
        if len(self.buf) >= 8:
            for fmt in (">Q", "<Q"):
                (t,) = struct.unpack_from(fmt, self.buf, 0)
                if _MIN_PLAUSIBLE_US <= t <= _MAX_PLAUSIBLE_US:
                    return fmt
        return ">Q"

    def time_at(self, i: int) -> int:
        value: int = struct.unpack_from(self.fmt, self.buf, i)[0]
        return value

    def record_start(self, i: int, previous_us: int | None) -> bool:
        """A plausible record at ``i``: a time near the previous one, then a frame start."""
        buf = self.buf
        if i + 9 > len(buf) or buf[i + 8] not in (MAGIC_V1, MAGIC_V2):
            return False
        t = self.time_at(i)
        if previous_us is None:
            return _MIN_PLAUSIBLE_US <= t <= _MAX_PLAUSIBLE_US
        return previous_us - _MAX_BACKSTEP_US <= t <= previous_us + _MAX_FORWARD_US

    def records(self) -> Iterator[TlogRecord]:
        buf = self.buf
        n = len(buf)
        i = 0
        previous: int | None = None
        if not self.record_start(0, None):
            i = self._search(0, None)
        while i + 9 <= n:
            t = self.time_at(i)
            length = _frame_length(buf, i + 8)
            end = i + 8 + (length or 0)
            if length is not None and (end == n or (end < n and self.record_start(end, t))):
                yield TlogRecord(t, buf[i + 8 : end])
                self.stats.records += 1
                previous = t
                i = end
                continue
            # The frame does not end where a record starts: hand over the bytes up to the
            # next plausible record and let the MAVLink decoder sort them out.
            self.stats.resyncs += 1
            nxt = self._search(i + 9, t)
            yield TlogRecord(t, buf[i + 8 : nxt])
            self.stats.records += 1
            previous = t
            i = nxt
        del previous
        self.stats.trailing_bytes = max(0, n - i)

    def _search(self, start: int, previous_us: int | None) -> int:
        buf = self.buf
        n = len(buf)
        j = start
        while j + 9 <= n:
            # Candidate record starts are 8 bytes before a magic byte.
            k1 = buf.find(MAGIC_V1, j + 8)
            k2 = buf.find(MAGIC_V2, j + 8)
            candidates = [k for k in (k1, k2) if k >= 0]
            if not candidates:
                return n
            k = min(candidates)
            if self.record_start(k - 8, previous_us):
                return k - 8
            j = k - 8 + 1
        return n


def iter_tlog(data: bytes, stats: TlogStats | None = None) -> Iterator[TlogRecord]:
    """The records of a tlog held in memory, in file order; ``stats`` is filled as it goes."""
    reader = _Reader(data)
    if stats is not None:
        reader.stats = stats
    yield from reader.records()


def read_tlog_capture(path: str | Path, stats: TlogStats | None = None) -> Capture:
    """A tlog as a capture: one chunk per record, at its logged host time."""
    data = Path(path).read_bytes()
    return Capture.from_timed(
        ((r.time_us * 1000, r.data) for r in iter_tlog(data, stats)), datagrams=True, utc=True
    )
