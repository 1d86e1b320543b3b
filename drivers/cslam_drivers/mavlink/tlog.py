"""Telemetry logs (.tlog, .mavlink): each MAVLink frame after the host time it arrived.

A record is an 8-byte unsigned microsecond UNIX time followed by one raw MAVLink v1 or v2
frame (QGroundControl, MAVProxy: big-endian time). Some tools wrote the time little-endian;
the byte order is chosen once per file, as the one that gives a plausible date for the first
record chain. Writers that cut frames short (or logs with torn writes) break the "time + whole
frame" pattern; the reader then looks for the next place where a plausible time is followed
by a frame start, and hands over the bytes in between as they are, so the stream decoder
judges them (and counts them) like any other corrupt input.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from cslam_drivers.transport.capture import Capture, SkippedPart

__all__ = ["TlogRecord", "TlogStats", "iter_tlog", "read_tlog_capture"]

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_MIN_DATED_US = 946_684_800_000_000  # 2000-01-01
_ORDER_SEARCH_BYTES = 65_536  # where the first record chain is looked for, per byte order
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
    leading_bytes: int = 0  # bytes before the first record (a damaged or cut-off start)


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
        self.fmt = ">Q"
        self.fmt = self._detect_order()
        self.stats = TlogStats()

    def _detect_order(self) -> str:
        """The byte order under which a record chain starts earliest in the file."""
        best: tuple[int, bool, str] | None = None
        for fmt in (">Q", "<Q"):
            self.fmt = fmt
            i = self._search(0, None, limit=_ORDER_SEARCH_BYTES)
            if i == len(self.buf):
                continue
            # Both orders can give a date at the same place (a small time read backwards
            # can look like 2052): the one whose next record follows closely wins.
            candidate = (i, not self._chains(i), fmt)
            if best is None or candidate < best:
                best = candidate
        return best[2] if best is not None else ">Q"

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
            # The first record: a date this century, or any time up to 2100 when the next
            # record chains to it (writers that cut every frame short never chain).
            if _MIN_DATED_US <= t <= _MAX_PLAUSIBLE_US:
                return True
            return t <= _MAX_PLAUSIBLE_US and self._chains(i)
        return previous_us - _MAX_BACKSTEP_US <= t <= previous_us + _MAX_FORWARD_US

    def _chains(self, i: int) -> bool:
        """The record at ``i`` is followed by the end of the file or a record close in time."""
        length = _frame_length(self.buf, i + 8)
        end = i + 8 + (length or 0)
        return length is not None and (
            end == len(self.buf) or self.record_start(end, self.time_at(i))
        )

    def records(self) -> Iterator[TlogRecord]:
        buf = self.buf
        n = len(buf)
        i = 0
        previous: int | None = None
        if not self.record_start(0, None):
            i = self._search(0, None)
            self.stats.leading_bytes = i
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

    def _search(self, start: int, previous_us: int | None, limit: int | None = None) -> int:
        """The first plausible record start at or after ``start`` (looking ``limit`` bytes
        far at most), else the buffer's length."""
        buf = self.buf
        n = len(buf)
        end = n if limit is None else min(n, start + limit)
        j = start
        while j + 9 <= end:
            # Candidate record starts are 8 bytes before a magic byte.
            k1 = buf.find(MAGIC_V1, j + 8, end)
            k2 = buf.find(MAGIC_V2, j + 8, end)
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
    """A tlog as a capture: one chunk per record, at its logged host time; bytes before
    the first record and a cut last record are the capture's ``skipped`` parts."""
    data = Path(path).read_bytes()
    st = stats if stats is not None else TlogStats()
    chunks = [(r.time_us * 1000, r.data) for r in iter_tlog(data, st)]
    skipped = []
    if st.leading_bytes:
        skipped.append(SkippedPart("bytes before the first tlog record", 1, st.leading_bytes))
    if st.trailing_bytes:
        skipped.append(SkippedPart("truncated last tlog record", 1, st.trailing_bytes))
    return Capture.from_timed(chunks, datagrams=True, utc=True, skipped=skipped)
