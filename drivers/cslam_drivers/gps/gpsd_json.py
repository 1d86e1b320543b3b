"""gpsd's JSON reports (one object per line, ``?WATCH={"enable":true,"json":true}``).

Many boats share one GNSS receiver through gpsd; its clients read what gpsd made of the
receiver's sentences rather than the sentences. The reports decoded, with gpsd's units
(degrees, metres, m/s, UTC ISO 8601 times):

- ``TPV`` -> :class:`GpsFix`: ``lat``/``lon``, ``altMSL`` (``alt`` from a gpsd before 3.20),
  ``geoidSep``, ``mode`` (the same numbering as :class:`FixMode`), ``status`` (gpsd's
  quality: 1 GPS, 2 DGPS, 3 RTK fixed, 4 RTK float, 5/6 dead reckoning, 7 surveyed time,
  8 simulated, 9 P(Y); absent means a plain fix), ``speed``, ``track``, ``magvar``,
  ``dgpsAge``/``dgpsSta``; ``time`` is the device stamp. The satellite count and HDOP come
  from the last ``SKY`` (gpsd reports them there, before the TPV of the cycle), the 1-sigma
  errors from the latest ``GST`` at most 1.5 s older than the fix: gpsd reports a cycle's
  GST after its TPV, so a fix carries the previous epoch's error statistics (they change
  over tens of seconds); waiting for its own would delay every fix by a cycle.
- ``SKY`` -> :class:`GpsDop`: the DOPs and the satellites used.
- ``GST`` -> :class:`GpsErrorEstimate`.
- ``ATT`` -> :class:`Heading` (``heading`` true, ``mheading`` magnetic), :class:`YawRate`
  (``rot``, degrees per minute, bow to starboard positive as NMEA's ROT) and
  :class:`Attitude` (``pitch``, ``roll``).

Other classes (VERSION, DEVICES, WATCH, DEVICE, AIS, ...) are valid reports without a
measurement, counted in ``ignored``. A line that is not a JSON object, or a report whose
fields have the wrong types, is an error (counted, skipped).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass
from typing import Any

from cslam_drivers.framing import ParseError, Resyncing
from cslam_hil.messages import (
    Attitude,
    FixMode,
    FixQuality,
    GpsDop,
    GpsErrorEstimate,
    GpsFix,
    Heading,
    HeadingReference,
    Message,
    Stamp,
    YawRate,
)

__all__ = ["GPSD_PORT", "WATCH_JSON", "GpsdJsonDecoder", "gpsd_time_ns", "watch_command"]

GPSD_PORT = 2947
WATCH_JSON = b'?WATCH={"enable":true,"json":true}\n'
_MAX_LINE = 65_536  # a SKY with every constellation's satellites is a few kB
_NS_PER_DAY = 86_400 * 1_000_000_000
_DEG = math.pi / 180.0
_SKY_MAX_AGE_NS = 2_000_000_000  # a SKY older than this describes another cycle
_GST_MAX_AGE_NS = 1_500_000_000  # a GST of the previous epoch still describes this one
_STATUS = {
    1: FixQuality.GPS,
    2: FixQuality.DGPS,
    3: FixQuality.RTK_FIXED,
    4: FixQuality.RTK_FLOAT,
    5: FixQuality.DEAD_RECKONING,
    6: FixQuality.DEAD_RECKONING,
    7: FixQuality.MANUAL,
    8: FixQuality.SIMULATION,
    9: FixQuality.PPS,
}


def watch_command(device: str = "") -> bytes:
    """The WATCH a client sends after connecting: JSON reports, of one device or all."""
    if not device:
        return WATCH_JSON
    return b'?WATCH={"enable":true,"json":true,"device":' + json.dumps(device).encode() + b"}\n"


def gpsd_time_ns(text: str) -> int:
    """UTC nanoseconds of a gpsd ISO 8601 time (``2018-09-07T19:40:57.500Z``)."""
    if not text.endswith("Z") or "T" not in text:
        raise ParseError(f"time: not a UTC ISO 8601 time: {text!r}")
    base, _, frac = text[:-1].partition(".")
    if frac and not frac.isdigit():
        raise ParseError(f"time: bad fraction: {text!r}")
    try:
        t = _dt.datetime.fromisoformat(base).replace(tzinfo=_dt.UTC)
    except ValueError:
        raise ParseError(f"time: {text!r}") from None
    return int(t.timestamp()) * 1_000_000_000 + int((frac + "000000000")[:9])


def _num(obj: dict[str, Any], key: str) -> float | None:
    v = obj.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParseError(f"{key}: not a number")
    try:
        f = float(v)  # an integer of 400 digits is valid JSON and no float
    except OverflowError:
        raise ParseError(f"{key}: out of range") from None
    if not math.isfinite(f):
        raise ParseError(f"{key}: not a number")
    return f


def _int(obj: dict[str, Any], key: str) -> int | None:
    v = obj.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int):
        raise ParseError(f"{key}: not an integer")
    return v


@dataclass(slots=True)
class _Sky:
    host_mono_ns: int
    hdop: float | None
    used: int | None


class GpsdJsonDecoder(Resyncing):
    """Newline-delimited gpsd JSON -> GNSS messages; see the module docstring."""

    def __init__(self) -> None:
        super().__init__()
        self.ignored = 0
        self._buf = b""
        self._sky: _Sky | None = None
        self._gst: tuple[int, GpsErrorEstimate] | None = None  # (epoch UTC ns, report)

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        self.stats.bytes_in += len(data)
        buf = self._buf + data if self._buf else data
        lines = buf.split(b"\n")
        self._buf = lines.pop()
        if len(self._buf) > _MAX_LINE:
            self._skip(len(self._buf))
            self._buf = b""
        out: list[Message] = []
        for line in lines:
            self._line(line.strip(), stamp, out)
        return out

    def flush(self, stamp: Stamp) -> list[Message]:
        out: list[Message] = []
        rest, self._buf = self._buf.strip(), b""
        if rest:
            self._line(rest, stamp, out)
        return out

    def _line(self, line: bytes, stamp: Stamp, out: list[Message]) -> None:
        if not line:
            return
        brace = line.find(b"{")
        if brace < 0:
            self._skip(len(line))
            return
        self._skip(brace)  # bytes before a report (a line joined after garbage)
        try:
            obj = json.loads(line[brace:])
        except (ValueError, RecursionError):  # not JSON, not UTF-8, too many digits or levels
            self._garbage = False
            self.stats.count_error("not JSON")
            return
        if not isinstance(obj, dict) or not isinstance(obj.get("class"), str):
            self._garbage = False
            self.stats.count_error("not a gpsd report")
            return
        self._garbage = False
        try:
            msgs = self._report(obj, stamp)
        except ParseError as exc:
            self.stats.count_error(str(exc))
            return
        if not msgs:
            self.ignored += 1
            return
        self.stats.frames += 1
        out.extend(msgs)

    def _report(self, obj: dict[str, Any], stamp: Stamp) -> list[Message]:
        kind = obj["class"]
        if kind == "TPV":
            return self._tpv(obj, stamp)
        if kind == "SKY":
            return self._sky_report(obj, stamp)
        if kind == "GST":
            return self._gst_report(obj, stamp)
        if kind == "ATT":
            return _att(obj, stamp)
        return []

    def _tpv(self, obj: dict[str, Any], stamp: Stamp) -> list[Message]:
        time_text = obj.get("time")
        device_ns = None
        if time_text is not None:
            if not isinstance(time_text, str):
                raise ParseError("time: not a string")
            device_ns = gpsd_time_ns(time_text)
        mode_value = _int(obj, "mode") or 0
        if not 0 <= mode_value <= 3:
            raise ParseError(f"mode: {mode_value} is not 0..3")
        mode = FixMode(mode_value)
        status = _int(obj, "status")
        if mode_value >= 2:
            quality: FixQuality | None = _STATUS.get(status if status is not None else 1)
        else:
            quality = FixQuality.INVALID if mode is FixMode.NO_FIX else None
        lat, lon = _num(obj, "lat"), _num(obj, "lon")
        if lat is not None and not -90.0 <= lat <= 90.0:
            raise ParseError("lat: out of range")
        if lon is not None and not -180.0 <= lon <= 180.0:
            raise ParseError("lon: out of range")
        alt = _num(obj, "altMSL")
        if alt is None:
            alt = _num(obj, "alt")
        sky = self._sky
        if sky is not None and stamp.host_mono_ns - sky.host_mono_ns > _SKY_MAX_AGE_NS:
            sky = None
        std_e = std_n = std_u = None
        if (
            self._gst is not None
            and device_ns is not None
            and 0 <= device_ns - self._gst[0] <= _GST_MAX_AGE_NS
        ):
            g = self._gst[1]
            std_e, std_n, std_u = g.std_lon_m, g.std_lat_m, g.std_alt_m
        if lat is None and lon is None and device_ns is None:
            return []  # no fix and no time yet: nothing to say
        dgps_station = _int(obj, "dgpsSta")
        return [
            GpsFix(
                host_mono_ns=stamp.host_mono_ns,
                host_utc_ns=stamp.host_utc_ns,
                device_ns=device_ns,
                lat_deg=lat,
                lon_deg=lon,
                alt_msl_m=alt,
                geoid_separation_m=_num(obj, "geoidSep"),
                quality=quality,
                mode=mode,
                num_satellites=sky.used if sky is not None else None,
                hdop=sky.hdop if sky is not None else None,
                std_east_m=std_e,
                std_north_m=std_n,
                std_up_m=std_u,
                speed_mps=_num(obj, "speed"),
                track_true_deg=_num(obj, "track"),
                magnetic_variation_deg=_num(obj, "magvar"),
                dgps_age_s=_num(obj, "dgpsAge"),
                dgps_station=dgps_station,
                time_of_day_ns=device_ns % _NS_PER_DAY if device_ns is not None else None,
                sentence="TPV",
            )
        ]

    def _sky_report(self, obj: dict[str, Any], stamp: Stamp) -> list[Message]:
        sats = obj.get("satellites", [])
        if not isinstance(sats, list) or not all(isinstance(s, dict) for s in sats):
            raise ParseError("satellites: not a list of objects")
        used_prns = tuple(
            int(s["PRN"]) for s in sats if s.get("used") is True and isinstance(s.get("PRN"), int)
        )
        used = _int(obj, "uSat")
        if used is None and sats:
            used = len(used_prns)
        hdop = _num(obj, "hdop")
        self._sky = _Sky(stamp.host_mono_ns, hdop, used)
        pdop, vdop = _num(obj, "pdop"), _num(obj, "vdop")
        if hdop is None and pdop is None and vdop is None and not used_prns:
            return []
        time_text = obj.get("time")
        return [
            GpsDop(
                host_mono_ns=stamp.host_mono_ns,
                host_utc_ns=stamp.host_utc_ns,
                device_ns=gpsd_time_ns(time_text) if isinstance(time_text, str) else None,
                satellites_used=used_prns,
                pdop=pdop,
                hdop=hdop,
                vdop=vdop,
            )
        ]

    def _gst_report(self, obj: dict[str, Any], stamp: Stamp) -> list[Message]:
        time_text = obj.get("time")
        device_ns = gpsd_time_ns(time_text) if isinstance(time_text, str) else None
        g = GpsErrorEstimate(
            host_mono_ns=stamp.host_mono_ns,
            host_utc_ns=stamp.host_utc_ns,
            device_ns=device_ns,
            time_of_day_ns=device_ns % _NS_PER_DAY if device_ns is not None else None,
            rms_range_residual_m=_num(obj, "rms"),
            std_semi_major_m=_num(obj, "major"),
            std_semi_minor_m=_num(obj, "minor"),
            semi_major_orientation_deg=_num(obj, "orient"),
            std_lat_m=_num(obj, "lat"),
            std_lon_m=_num(obj, "lon"),
            std_alt_m=_num(obj, "alt"),
        )
        if device_ns is not None:
            self._gst = (device_ns, g)
        return [g]


def _att(obj: dict[str, Any], stamp: Stamp) -> list[Message]:
    time_text = obj.get("time")
    device_ns = gpsd_time_ns(time_text) if isinstance(time_text, str) else None
    common: dict[str, Any] = {
        "host_mono_ns": stamp.host_mono_ns,
        "host_utc_ns": stamp.host_utc_ns,
        "device_ns": device_ns,
    }
    out: list[Message] = []
    for key, ref in (("heading", HeadingReference.TRUE), ("mheading", HeadingReference.MAGNETIC)):
        deg = _num(obj, key)
        if deg is not None:
            rad = math.fmod(deg * _DEG, 2.0 * math.pi)
            out.append(
                Heading(
                    **common, heading_rad=rad + 2.0 * math.pi if rad < 0 else rad, reference=ref,
                    sentence="ATT",
                )
            )  # fmt: skip
    rot = _num(obj, "rot")
    if rot is not None:
        out.append(YawRate(**common, yaw_rate_radps=-rot * _DEG / 60.0, sentence="ATT"))
    pitch, roll = _num(obj, "pitch"), _num(obj, "roll")
    if pitch is not None or roll is not None:
        out.append(
            Attitude(
                **common,
                pitch_rad=pitch * _DEG if pitch is not None else None,
                roll_rad=roll * _DEG if roll is not None else None,
                source="ATT",
            )
        )
    return out
