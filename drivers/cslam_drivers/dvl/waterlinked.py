"""Water Linked DVL-A50/A125 JSON protocol (TCP port 16171, one JSON object per line).

``velocity`` / ``velocity_water`` reports become :class:`DvlVelocity` in the DVL's
forward-right-down axes (the vehicle's if a mounting rotation is configured on the DVL),
``position_local`` (dead reckoning) becomes :class:`DvlDeadReckoning`. Command responses
and unknown report types are valid frames that carry no measurement: they are counted in
``ignored``. ``time_of_validity`` (Unix microseconds, mid-ping) is the device time.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from cslam_drivers.framing import ParseError, Resyncing
from cslam_hil.messages import (
    DvlDeadReckoning,
    DvlFrame,
    DvlTracking,
    DvlVelocity,
    Message,
    Stamp,
)

__all__ = ["TCP_PORT", "WaterLinkedDecoder", "encode_waterlinked", "parse_waterlinked"]

TCP_PORT = 16171
_MAX_LINE = 16_384


def _finite(v: object, what: str) -> float:
    """``v`` as a finite float. JSON integers are unbounded in Python: a 400-digit one
    does not fit a float (OverflowError), and must be a bad field, not an exception."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParseError(f"{what}: missing or not a number")
    try:
        f = float(v)
    except OverflowError:
        raise ParseError(f"{what}: out of range") from None
    if not math.isfinite(f):
        raise ParseError(f"{what}: not finite")
    return f


def _number(obj: dict[str, Any], key: str) -> float:
    return _finite(obj.get(key), key)


def _transducer_id(t: object) -> int:
    """The sort key of one transducer report (its beam number; 0 when absent)."""
    if not isinstance(t, dict):
        raise ParseError("transducer: not an object")
    tid = t.get("id", 0)
    if isinstance(tid, bool) or not isinstance(tid, int):
        raise ParseError("transducer id: not an integer")
    return tid


def _opt_number(obj: dict[str, Any], key: str) -> float | None:
    return _number(obj, key) if obj.get(key) is not None else None


def _velocity(obj: dict[str, Any], stamp: Stamp, tracking: DvlTracking) -> DvlVelocity:
    vx, vy, vz = _number(obj, "vx"), _number(obj, "vy"), _number(obj, "vz")
    valid = obj.get("velocity_valid")
    if not isinstance(valid, bool):
        raise ParseError("velocity_valid: missing or not a boolean")
    cov = obj.get("covariance")
    covariance: tuple[float, ...] | None = None
    if cov is not None:
        if not (
            isinstance(cov, list)
            and len(cov) == 3
            and all(isinstance(r, list) and len(r) == 3 for r in cov)
        ):
            raise ParseError("covariance: not a 3x3 list")
        covariance = tuple(_finite(x, "covariance") for row in cov for x in row)
    ranges: list[float | None] = []
    beam_v: list[float | None] = []
    beam_ok: list[bool] = []
    transducers = obj.get("transducers", [])
    if not isinstance(transducers, list):
        raise ParseError("transducers: not a list")
    for t in sorted(transducers, key=_transducer_id):
        ok = bool(t.get("beam_valid", False))
        dist = _number(t, "distance")
        beam_ok.append(ok)
        ranges.append(dist if ok and dist > 0 else None)
        beam_v.append(_number(t, "velocity") if ok else None)
    tov = obj.get("time_of_validity")
    device_ns = None
    if isinstance(tov, int) and not isinstance(tov, bool) and 0 <= tov < 10**17:
        device_ns = tov * 1000  # Unix microseconds
    altitude = _opt_number(obj, "altitude")
    status = obj.get("status")
    return DvlVelocity(
        host_mono_ns=stamp.host_mono_ns,
        host_utc_ns=stamp.host_utc_ns,
        device_ns=device_ns,
        velocity_mps=(vx, vy, vz) if valid else None,
        frame=DvlFrame.FRD,
        valid=valid,
        tracking=tracking,
        figure_of_merit_mps=_opt_number(obj, "fom"),
        covariance_mps2=covariance,
        altitude_m=altitude if altitude is not None and altitude >= 0 else None,
        beam_ranges_m=tuple(ranges),
        beam_velocities_mps=tuple(beam_v),
        beam_valid=tuple(beam_ok),
        status=status if isinstance(status, int) and not isinstance(status, bool) else None,
        source="waterlinked",
    )


def _position(obj: dict[str, Any], stamp: Stamp) -> DvlDeadReckoning:
    ts = _number(obj, "ts")
    if not 0.0 <= ts < 1e11:  # Unix seconds; beyond year 5000 is not a time
        raise ParseError("ts: out of range")
    status = obj.get("status", 0)
    if not isinstance(status, int) or isinstance(status, bool):
        raise ParseError("status: not an integer")
    return DvlDeadReckoning(
        host_mono_ns=stamp.host_mono_ns,
        host_utc_ns=stamp.host_utc_ns,
        device_ns=round(ts * 1e9),
        position_m=(_number(obj, "x"), _number(obj, "y"), _number(obj, "z")),
        std_m=_number(obj, "std"),
        roll_deg=_number(obj, "roll"),
        pitch_deg=_number(obj, "pitch"),
        yaw_deg=_number(obj, "yaw"),
        status=status,
        source="waterlinked",
    )


def parse_waterlinked(line: bytes, stamp: Stamp) -> Message | None:
    """Decode one JSON line; None for valid objects without a measurement (responses).
    Raises ParseError on malformed JSON or missing/mistyped fields."""
    try:
        obj = json.loads(line)
    except ValueError:  # not JSON, not UTF-8, or an integer beyond Python's digit limit
        raise ParseError("not JSON") from None
    except RecursionError:
        raise ParseError("JSON nested too deeply") from None
    if not isinstance(obj, dict):
        raise ParseError("not a JSON object")
    kind = obj.get("type")
    if kind == "velocity":
        tracking = DvlTracking.WATER if obj.get("tracking_mode") == "water" else DvlTracking.BOTTOM
        return _velocity(obj, stamp, tracking)
    if kind == "velocity_water":
        return _velocity(obj, stamp, DvlTracking.WATER)
    if kind == "position_local":
        return _position(obj, stamp)
    if isinstance(kind, str):
        return None
    raise ParseError("no report type")


_ENCODE = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


def encode_waterlinked(report: Mapping[str, Any]) -> bytes:
    """One report as the DVL sends it: compact JSON, ASCII, one line. ValueError for
    values JSON cannot carry (NaN, infinities: the DVL never sends them)."""
    line = _ENCODE(report)
    if len(line) >= _MAX_LINE:
        raise ValueError(f"a report line is under {_MAX_LINE} bytes")
    return line.encode("ascii") + b"\n"


class WaterLinkedDecoder(Resyncing):
    """Newline-delimited JSON stream decoder for the Water Linked DVL. Bytes before a
    report's ``{`` and lines that hold none are resynchronizations; a line whose reports
    all fail to parse is an error."""

    def __init__(self) -> None:
        super().__init__()
        self.ignored = 0
        self._buf = b""
        self._dropping = False

    def _line(self, line: bytes, stamp: Stamp, out: list[Message]) -> None:
        if self._dropping:
            self.stats.skipped_bytes += len(line)
            self._dropping = False
            return
        if len(line) > _MAX_LINE:
            self._garbage = False  # an over-long line is a resync of its own, as in PD6
            self._skip(len(line))
            return
        text = line.strip()
        if not text:
            return
        brace = text.find(b"{")
        if brace < 0:
            self._skip(len(text))
            return
        first_error = ""
        while brace >= 0:
            # A line joined mid-object (or after garbage) is read from the first '{' that
            # starts a valid report.
            try:
                msg = parse_waterlinked(text[brace:], stamp)
            except ParseError as e:
                first_error = first_error or str(e)
                brace = text.find(b"{", brace + 1)
                continue
            self._skip(brace)
            self._garbage = False
            if msg is None:
                self.ignored += 1
            else:
                self.stats.frames += 1
                out.append(msg)
            return
        self._garbage = False
        self.stats.count_error(first_error)

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        self.stats.bytes_in += len(data)
        buf = self._buf + data if self._buf else data
        out: list[Message] = []
        lines = buf.split(b"\n")
        rest = lines.pop()
        for line in lines:
            self._line(line, stamp, out)
        if self._dropping and not lines:
            # Still inside the over-long line being dropped.
            self.stats.skipped_bytes += len(rest)
            rest = b""
        elif len(rest) > _MAX_LINE:
            self._garbage = False
            self._skip(len(rest))
            self._dropping = True
            rest = b""
        self._buf = rest
        return out

    def flush(self, stamp: Stamp) -> list[Message]:
        out: list[Message] = []
        rest, self._buf = self._buf, b""
        self._line(rest, stamp, out)
        self._dropping = False
        return out
