"""Teledyne RDI PD6: ASCII lines, one burst per ensemble, no checksum.

Lines (``:XX,`` then comma-separated, right-justified fields, CR LF):
``:SA`` pitch, roll, heading (deg); ``:TS`` time, salinity, temperature, depth, speed of sound,
BIT; ``:RA`` pressure and four beam ranges (Pathfinder); ``:WI/:WS/:WE`` water-mass velocity in
instrument/ship/earth axes; ``:BI/:BS/:BE`` bottom-track velocity (mm/s, status A/V);
``:WD/:BD`` distance made good, range to bottom and time since last good velocity.
PD6 reports the vehicle's velocity (the bottom is stationary), unlike PD0. A burst ends at
``:BD`` (always last); a burst cut short is ended by the next ``:SA``/``:TS``.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field

from cslam_drivers.framing import ParseError, Resyncing
from cslam_hil.messages import Attitude, DvlFrame, DvlTracking, DvlVelocity, Message, Stamp

__all__ = ["Pd6Burst", "Pd6Decoder", "Pd6Line", "parse_pd6_line", "pd6_messages"]

_INVALID = -32768
_MAX_LINE = 120
_KINDS = {"SA", "TS", "RA", "WI", "WS", "WE", "WD", "BI", "BS", "BE", "BD"}
_FRAMES = {"I": DvlFrame.INSTRUMENT, "S": DvlFrame.SHIP, "E": DvlFrame.EARTH}
_DEG = 3.141592653589793 / 180.0


@dataclass(frozen=True, slots=True)
class Pd6Line:
    """One decoded line: its two-letter kind and numeric fields (status letter apart)."""

    kind: str
    values: tuple[float, ...]
    status: str | None = None  # "A" good / "V" bad, velocity lines only
    time_ns: int | None = None  # :TS only: the instrument's time, UTC ns


def _num(s: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise ParseError(f"bad number {s.strip()!r}") from None


def parse_pd6_line(line: bytes) -> Pd6Line:
    """Decode one PD6 line (with or without CR LF). Raises ParseError."""
    try:
        text = line.decode("ascii").strip()
    except UnicodeDecodeError:
        raise ParseError("non-ASCII byte") from None
    if len(text) < 4 or text[0] != ":" or text[3] != ",":
        raise ParseError("not a PD6 line")
    kind = text[1:3]
    if kind not in _KINDS:
        raise ParseError("unknown PD6 line")
    parts = [p.strip() for p in text[4:].split(",")]
    if kind in ("BI", "BS", "BE", "WI", "WS", "WE"):
        n = 4 if kind[1] == "I" else 3
        if len(parts) != n + 1 or parts[-1] not in ("A", "V"):
            raise ParseError(f":{kind} needs {n} velocities and A/V")
        return Pd6Line(kind, tuple(_num(p) for p in parts[:n]), parts[-1])
    if kind == "TS":
        if len(parts) != 6 or len(parts[0]) != 14 or not parts[0].isdigit():
            raise ParseError(":TS malformed")
        t = parts[0]
        try:
            when = _dt.datetime(
                2000 + int(t[0:2]),
                int(t[2:4]),
                int(t[4:6]),
                int(t[6:8]),
                int(t[8:10]),
                int(t[10:12]),
                tzinfo=_dt.UTC,
            )
        except ValueError:
            raise ParseError(":TS bad time") from None
        ns = int(when.timestamp()) * 1_000_000_000 + int(t[12:14]) * 10_000_000
        return Pd6Line(kind, tuple(_num(p) for p in parts[1:]), None, ns)
    want = {"SA": 3, "RA": 5, "WD": 5, "BD": 5}[kind]
    if len(parts) != want:
        raise ParseError(f":{kind} needs {want} fields")
    return Pd6Line(kind, tuple(_num(p) for p in parts))


@dataclass(slots=True)
class Pd6Burst:
    """The lines of one ensemble, by kind."""

    lines: dict[str, Pd6Line] = field(default_factory=dict)


def _velocity(line: Pd6Line, burst: Pd6Burst, stamp: Stamp, tracking: DvlTracking) -> DvlVelocity:
    raw = line.values
    good = line.status == "A" and all(v != _INVALID for v in raw[:3])
    ts = burst.lines.get("TS")
    dist = burst.lines.get("BD" if tracking is DvlTracking.BOTTOM else "WD")
    ra = burst.lines.get("RA")
    err = None
    if len(raw) == 4 and good and raw[3] != _INVALID:
        err = raw[3] / 1000.0
    altitude = None
    if dist is not None and tracking is DvlTracking.BOTTOM and dist.values[3] > 0:
        altitude = dist.values[3]
    ranges: tuple[float | None, ...] = ()
    if ra is not None:
        ranges = tuple(None if r <= 0 else r / 10.0 for r in ra.values[1:5])
    return DvlVelocity(
        host_mono_ns=stamp.host_mono_ns,
        host_utc_ns=stamp.host_utc_ns,
        device_ns=None if ts is None else ts.time_ns,
        velocity_mps=(raw[0] / 1000.0, raw[1] / 1000.0, raw[2] / 1000.0) if good else None,
        frame=_FRAMES[line.kind[1]],
        valid=good,
        tracking=tracking,
        error_velocity_mps=err,
        altitude_m=altitude,
        beam_ranges_m=ranges,
        speed_of_sound_mps=None if ts is None else ts.values[3],
        temperature_c=None if ts is None else ts.values[1],
        source="PD6",
    )


def pd6_messages(burst: Pd6Burst, stamp: Stamp, prefer: tuple[DvlFrame, ...]) -> list[Message]:
    """Messages of one burst: bottom-track velocity in the first preferred frame present
    (a valid one before an invalid one), water-track velocity likewise when valid, and the
    attitude from ``:SA``."""
    out: list[Message] = []
    for tracking, letter in ((DvlTracking.BOTTOM, "B"), (DvlTracking.WATER, "W")):
        present = [
            burst.lines[k]
            for f in prefer
            if (k := letter + {"instrument": "I", "ship": "S", "earth": "E"}[f.value])
            in burst.lines
        ]
        if not present:
            continue
        chosen = next((ln for ln in present if ln.status == "A"), present[0])
        v = _velocity(chosen, burst, stamp, tracking)
        if tracking is DvlTracking.BOTTOM or v.valid:
            out.append(v)
    sa = burst.lines.get("SA")
    if sa is not None:
        pitch, roll, heading = sa.values
        ts = burst.lines.get("TS")
        out.append(
            Attitude(
                host_mono_ns=stamp.host_mono_ns,
                host_utc_ns=stamp.host_utc_ns,
                device_ns=None if ts is None else ts.time_ns,
                roll_rad=roll * _DEG,
                pitch_rad=pitch * _DEG,
                yaw_rad=(heading % 360.0) * _DEG,
                source="PD6",
            )
        )
    return out


class Pd6Decoder(Resyncing):
    """PD6 stream decoder: lines into bursts into messages.

    ``prefer`` orders the frames taken for the velocity (default ship axes, the vehicle's
    own, then instrument, then earth). Lines that do not parse are errors; bytes outside
    ``:``-lines are resynchronizations.
    """

    def __init__(
        self,
        prefer: tuple[DvlFrame, ...] = (DvlFrame.SHIP, DvlFrame.INSTRUMENT, DvlFrame.EARTH),
    ) -> None:
        allowed = (DvlFrame.SHIP, DvlFrame.INSTRUMENT, DvlFrame.EARTH)
        if not prefer or any(f not in allowed for f in prefer):
            raise ValueError("prefer must list PD6 frames: SHIP, INSTRUMENT, EARTH")
        super().__init__()
        self._prefer = prefer
        self._buf = b""
        self._burst = Pd6Burst()
        self._dropping = False

    def _emit(self, stamp: Stamp, out: list[Message]) -> None:
        if self._burst.lines:
            msgs = pd6_messages(self._burst, stamp, self._prefer)
            if msgs:
                self.stats.frames += 1
                out.extend(msgs)
            self._burst = Pd6Burst()

    def _line(self, line: bytes, stamp: Stamp, out: list[Message]) -> None:
        try:
            parsed = parse_pd6_line(line)
        except ParseError as e:
            self.stats.count_error(str(e))
            return
        if parsed.kind in ("SA", "TS") and (
            parsed.kind in self._burst.lines
            or any(k not in ("SA", "TS") for k in self._burst.lines)
        ):
            self._emit(stamp, out)  # a new ensemble began before the last one ended
        self._burst.lines[parsed.kind] = parsed
        if parsed.kind == "BD":
            self._emit(stamp, out)

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        self.stats.bytes_in += len(data)
        buf = self._buf + data if self._buf else data
        out: list[Message] = []
        lines = buf.replace(b"\r", b"\n").split(b"\n")
        rest = lines.pop()  # after the last line end: incomplete
        for line in lines:
            self._take(line, stamp, out)
        if self._dropping and not lines:
            # Still inside the over-long line being dropped.
            self.stats.skipped_bytes += len(rest)
            rest = b""
        elif len(rest) > _MAX_LINE:
            # No line end where one must be: drop it, go on at the next line.
            self._garbage = False
            self._skip(len(rest))
            self._dropping = True
            rest = b""
        self._buf = rest
        return out

    def _take(self, line: bytes, stamp: Stamp, out: list[Message]) -> None:
        if self._dropping:
            self.stats.skipped_bytes += len(line)
            self._dropping = False
            return
        if not line:
            return
        if len(line) > _MAX_LINE:
            self._garbage = False
            self._skip(len(line))
            return
        colon = line.rfind(b":")  # a PD6 line has one ':', at its start
        if colon != 0:
            # Bytes before a line start are garbage; the line from its ':' is still read.
            self._skip(len(line) if colon < 0 else colon)
            if colon < 0:
                return
            line = line[colon:]
        self._garbage = False
        self._line(line, stamp, out)

    def flush(self, stamp: Stamp) -> list[Message]:
        out: list[Message] = []
        rest, self._buf = self._buf, b""
        self._take(rest, stamp, out)
        self._dropping = False
        self._emit(stamp, out)
        return out
