"""NMEA 0183: sentence framing, checksum, and decoding of the sentences the runtime uses.

Decoded: GGA, RMC, GLL, GNS (-> GpsFix), VTG in both layouts (-> GpsVelocity), GST
(-> GpsErrorEstimate), GSA (-> GpsDop), ZDA (-> GpsTime), HDT and THS (true Heading), HDG and
HDM (magnetic Heading), ROT (YawRate), PASHR in the attitude form (Heading + Attitude).
Dispatch is on the three-letter sentence type whatever the talker, as gpsd does. Other valid
sentences (GSV, AIS, proprietary) are framed, checked and ignored.

Rules follow gpsd's lexer: a sentence is ``$`` or ``!``, printable characters, ``*HH`` and a
line end; a ``$`` inside a sentence starts a new one; a missing or wrong checksum rejects the
sentence; an empty field means "not reported" (None), never zero.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np

from cslam_drivers._construct import constructor
from cslam_drivers.framing import ParseError, Resyncing
from cslam_hil.messages import (
    Attitude,
    FaaMode,
    FixMode,
    FixQuality,
    GpsDop,
    GpsErrorEstimate,
    GpsFix,
    GpsTime,
    GpsVelocity,
    Heading,
    HeadingReference,
    Message,
    Stamp,
    YawRate,
)

__all__ = [
    "MAX_SENTENCE_BYTES",
    "NmeaContext",
    "NmeaDecoder",
    "NmeaSentence",
    "encode_nmea",
    "nmea_checksum",
    "parse_nmea",
    "split_nmea",
]

# gpsd accepts up to 130 characters (the standard says 82); longer lines are not NMEA.
MAX_SENTENCE_BYTES = 130

_KNOT_MPS = 1852.0 / 3600.0
_KMH_MPS = 1000.0 / 3600.0
_DEG = math.pi / 180.0
_TWO_PI = 2.0 * math.pi
_NS_PER_S = 1_000_000_000
_NS_PER_DAY = 86_400 * _NS_PER_S
_EPOCH = _dt.date(1970, 1, 1)
_HEX = frozenset(b"0123456789abcdefABCDEF")
_HEX_BYTE = {
    f"{a}{b}".encode(): int(f"{a}{b}", 16)
    for a in "0123456789abcdefABCDEF"
    for b in "0123456789abcdefABCDEF"
}
_BATCH_MIN_LINES = 8  # below this, checking lines one by one is cheaper than numpy
_FAA = {m.value: m for m in FaaMode}
_QUALITY = {str(q.value): q for q in FixQuality}
_MODES = (FixMode.UNKNOWN, FixMode.NO_FIX, FixMode.FIX_2D, FixMode.FIX_3D)


class NmeaSentence(NamedTuple):
    """A framed, checksum-verified sentence: ``talker`` ("GP", "" for proprietary),
    ``kind`` ("GGA", "PASHR"), and the comma-separated fields after the tag."""

    talker: str
    kind: str
    fields: list[str]


@dataclass(slots=True)
class NmeaContext:
    """What one sentence needs from earlier ones: the UTC date (GGA carries only a time),
    the latest GST and GSA. :class:`NmeaDecoder` keeps it up to date; ``parse_nmea`` only
    reads it."""

    date: _dt.date | None = None
    last_time_of_day_ns: int | None = None
    gst: GpsErrorEstimate | None = None
    gsa_mode: FixMode = FixMode.UNKNOWN
    gsa_time_of_day_ns: int | None = None
    fix_mode: FixMode = FixMode.UNKNOWN  # from the latest GGA/GNS/GSA ...
    fix_mode_tod_ns: int | None = None  # ... of this epoch
    max_age_ns: int = 1_500_000_000  # GST/GSA older than this (epoch time) are not used
    extra: dict[str, object] = field(default_factory=dict)


def nmea_checksum(data: bytes) -> int:
    """The XOR of ``data``'s bytes: a sentence's checksum, over what lies between its
    ``$`` (or ``!``) and its ``*``."""
    # Fold the bytes as one integer: XOR of halves until one byte is left (all in C).
    n = len(data)
    if n == 0:
        return 0
    v = int.from_bytes(data, "little")
    width = 1
    while width < n:
        width <<= 1
    bits = width * 4
    while bits >= 8:
        v = (v >> bits) ^ (v & ((1 << bits) - 1))
        bits >>= 1
    return v


def split_nmea(sentence: bytes) -> NmeaSentence:
    """Frame one sentence (with or without its line end); raise ParseError if invalid."""
    s = sentence.rstrip(b"\r\n") if sentence[-1:] in (b"\n", b"\r") else sentence
    if len(s) < 6 or s[0] not in (0x24, 0x21):  # '$' or '!'
        raise ParseError("not an NMEA sentence")
    if len(s) > MAX_SENTENCE_BYTES:
        raise ParseError("sentence too long")
    star = s.rfind(b"*")
    if star < 0 or star != len(s) - 3:
        raise ParseError("missing checksum")
    hh = s[star + 1 :]
    if hh[0] not in _HEX or hh[1] not in _HEX:
        raise ParseError("malformed checksum")
    body = s[1:star]
    if nmea_checksum(body) != int(hh, 16):
        raise ParseError("checksum mismatch")
    if not body.isascii():
        raise ParseError("non-ASCII byte")
    text = body.decode("ascii")
    if not text.isprintable():
        raise ParseError("non-printable character")
    return _tag(text)


def encode_nmea(body: str, start: str = "$") -> bytes:
    """The sentence ``$body*HH`` and CR LF, as a device sends it (``start`` "!" for AIS).

    ``body`` is the tag and the fields ("GPHDT,274.07,T"). ValueError if the sentence would
    not be one: characters other than printable ASCII, a ``$``, ``!`` or ``*`` inside, or
    longer than :data:`MAX_SENTENCE_BYTES`.
    """
    if start not in ("$", "!"):
        raise ValueError(f"an NMEA sentence starts with $ or !, not {start!r}")
    if not (body.isascii() and body.isprintable()) or any(c in body for c in "$!*"):
        raise ValueError(f"not an NMEA sentence body: {body!r}")
    if len(body) + 4 > MAX_SENTENCE_BYTES:
        raise ValueError(f"NMEA sentence over {MAX_SENTENCE_BYTES} characters: {body!r}")
    raw = body.encode("ascii")
    return b"%s%s*%02X\r\n" % (start.encode("ascii"), raw, nmea_checksum(raw))


_TAG_CACHE: dict[str, tuple[str, str]] = {}  # tag -> (talker, kind), for valid tags


def _tag(text: str) -> NmeaSentence:
    parts = text.split(",")
    tag = parts[0]
    known = _TAG_CACHE.get(tag)
    if known is not None:
        return NmeaSentence(known[0], known[1], parts[1:])
    sentence = _check_tag(tag, parts)
    if len(_TAG_CACHE) > 1024:
        _TAG_CACHE.clear()
    _TAG_CACHE[tag] = (sentence.talker, sentence.kind)
    return sentence


def _check_tag(tag: str, parts: list[str]) -> NmeaSentence:
    if len(tag) < 2 or not tag.isalnum():
        raise ParseError("malformed tag")
    if tag[0] == "P":
        if len(tag) >= 4:
            return NmeaSentence("", tag, parts[1:])
        raise ParseError("malformed proprietary tag")
    if len(tag) < 5:
        raise ParseError("malformed tag")
    # Talker + type; a few instruments use longer types ($GYOACC), matched as they are.
    return NmeaSentence(tag[:2], tag[2:], parts[1:])


# --- field helpers -----------------------------------------------------------------------


def _f(s: str) -> float | None:
    if not s:
        return None
    try:
        v = float(s)
    except ValueError:
        raise ParseError(f"bad number {s!r}") from None
    if not math.isfinite(v):
        raise ParseError(f"bad number {s!r}")
    return v


def _i(s: str) -> int | None:
    if not s:
        return None
    try:
        return int(s)
    except ValueError:
        raise ParseError(f"bad integer {s!r}") from None


def _get(fields: list[str], i: int) -> str:
    return fields[i] if i < len(fields) else ""


_ANGLE_CACHE: dict[tuple[str, str, str], float] = {}  # GGA/RMC/GLL of an epoch repeat them


def _angle(value: str, hemi: str, neg: str, deg_digits: int, limit: float) -> float | None:
    """ddmm.mmmm (or dddmm.mmmm) and hemisphere letter to signed degrees."""
    if not value:
        return None
    key = (value, hemi, neg)
    cached = _ANGLE_CACHE.get(key)
    if cached is not None:
        return cached
    out = _parse_angle(value, hemi, neg, deg_digits, limit)
    if len(_ANGLE_CACHE) > 4096:
        _ANGLE_CACHE.clear()
    _ANGLE_CACHE[key] = out
    return out


def _parse_angle(value: str, hemi: str, neg: str, deg_digits: int, limit: float) -> float:
    dot = value.find(".")
    cut = (len(value) if dot < 0 else dot) - 2
    if cut < 0 or cut > deg_digits:
        raise ParseError(f"bad coordinate {value!r}")
    try:
        deg = int(value[:cut]) if cut else 0
        minutes = float(value[cut:])
    except ValueError:
        raise ParseError(f"bad coordinate {value!r}") from None
    if not (0.0 <= minutes < 60.0) or deg < 0:
        raise ParseError(f"bad coordinate {value!r}")
    out = deg + minutes / 60.0
    if out > limit:
        raise ParseError(f"coordinate out of range {value!r}")
    if hemi == neg:
        return -out
    if hemi and hemi not in "NSEW":
        raise ParseError(f"bad hemisphere {hemi!r}")
    return out


_TOD_CACHE: dict[str, int] = {}  # the sentences of one epoch repeat its time string


def _time_of_day_ns(s: str) -> int | None:
    """hhmmss[.sss] to integer nanoseconds since midnight, exactly."""
    if not s:
        return None
    cached = _TOD_CACHE.get(s)
    if cached is not None:
        return cached
    value = _parse_time_of_day_ns(s)
    if len(_TOD_CACHE) > 4096:
        _TOD_CACHE.clear()
    _TOD_CACHE[s] = value
    return value


def _parse_time_of_day_ns(s: str) -> int:
    if len(s) < 6 or not s[:6].isdigit():
        raise ParseError(f"bad time {s!r}")
    hh, mm, ss = int(s[0:2]), int(s[2:4]), int(s[4:6])
    frac_ns = 0
    if len(s) > 6:
        if s[6] != "." or not (s[7:].isdigit() or s[7:] == ""):
            raise ParseError(f"bad time {s!r}")
        frac = s[7:16]
        frac_ns = int(frac.ljust(9, "0")) if frac else 0
    if hh > 23 or mm > 59 or ss > 60:
        raise ParseError(f"bad time {s!r}")
    return ((hh * 60 + mm) * 60 + ss) * _NS_PER_S + frac_ns


def _date_ddmmyy(s: str) -> _dt.date | None:
    if not s:
        return None
    if len(s) != 6 or not s.isdigit():
        raise ParseError(f"bad date {s!r}")
    yy = int(s[4:6])
    # Two-digit years: NMEA receivers of the GPS era, 1980-2079.
    year = 1900 + yy if yy >= 80 else 2000 + yy
    try:
        return _dt.date(year, int(s[2:4]), int(s[0:2]))
    except ValueError:
        raise ParseError(f"bad date {s!r}") from None


def _utc_ns(date: _dt.date | None, tod_ns: int | None) -> int | None:
    if date is None or tod_ns is None:
        return None
    return (date - _EPOCH).days * _NS_PER_DAY + tod_ns


def _faa(s: str) -> FaaMode | None:
    # Receivers put vendor letters here (``V`` for invalid in some): an unknown letter is
    # "not reported", not a broken sentence; "V" is read as not valid.
    if not s:
        return None
    if s[0] == "V":
        return FaaMode.NOT_VALID
    return _FAA.get(s[0])


def _heading_rad(deg: float | None) -> float | None:
    if deg is None:
        return None
    if not (-360.0 <= deg <= 360.0):
        raise ParseError(f"heading out of range {deg}")
    return (deg * _DEG) % _TWO_PI


def _fresh(ctx: NmeaContext, t_ns: int | None, tod: int | None) -> bool:
    if t_ns is None or tod is None:
        return False
    d = (tod - t_ns) % _NS_PER_DAY
    return d <= ctx.max_age_ns


# --- sentence decoders --------------------------------------------------------------------

_Decoder = Callable[[NmeaSentence, Stamp, NmeaContext], list[Message]]

_GpsFix = constructor(GpsFix)
_GpsVelocity = constructor(GpsVelocity)
_GpsDop = constructor(GpsDop)
_GpsErrorEstimate = constructor(GpsErrorEstimate)
_GpsTime = constructor(GpsTime)
_Heading = constructor(Heading)
_YawRate = constructor(YawRate)


def _epoch_mode(ctx: NmeaContext, tod: int | None) -> FixMode:
    """Dimension of a valid fix from a sentence that does not say it (RMC, GLL): what the
    GGA/GNS/GSA of the same epoch said, else 2D."""
    if ctx.fix_mode is not FixMode.UNKNOWN and tod is not None and ctx.fix_mode_tod_ns == tod:
        return ctx.fix_mode if ctx.fix_mode >= FixMode.FIX_2D else FixMode.FIX_2D
    return FixMode.FIX_2D


def _fix(
    s: NmeaSentence,
    st: Stamp,
    ctx: NmeaContext | None,
    date: _dt.date | None,
    tod: int | None,
    lat: float | None,
    lon: float | None,
    mode: FixMode,
    **fields: Any,
) -> list[Message]:
    """The GpsFix of a GGA, RMC, GLL or GNS, dated ``date`` at ``tod``; with ``ctx``, the
    position errors of the epoch's GST (a GLL carries no epoch to match one by)."""
    se = sn = su = None
    if ctx is not None:
        gst = ctx.gst
        if gst is not None and _fresh(ctx, gst.time_of_day_ns, tod):
            se, sn, su = gst.std_lon_m, gst.std_lat_m, gst.std_alt_m
    return [
        _GpsFix(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            device_ns=_utc_ns(date, tod),
            lat_deg=lat,
            lon_deg=lon,
            mode=mode,
            std_east_m=se,
            std_north_m=sn,
            std_up_m=su,
            time_of_day_ns=tod,
            sentence=s.kind,
            talker=s.talker,
            **fields,
        )
    ]


def _gga(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) < 9:
        raise ParseError("GGA: too few fields")
    tod = _time_of_day_ns(f[0])
    lat = _angle(f[1], f[2], "S", 2, 90.0)
    lon = _angle(f[3], f[4], "W", 3, 180.0)
    q = f[5]
    quality = _QUALITY.get(q) if q else None
    if q and quality is None:
        raise ParseError(f"GGA: bad quality {q!r}")
    alt = _f(_get(f, 8))
    sats = _i(f[6])
    if quality is None or quality is FixQuality.INVALID or lat is None:
        mode = FixMode.NO_FIX
    elif sats == 0 and quality <= FixQuality.RTK_FLOAT:
        # A satellite fix from no satellites is stale output (as gpsd judges it too).
        mode = FixMode.NO_FIX
    elif _fresh(ctx, ctx.gsa_time_of_day_ns, tod) and ctx.gsa_mode is not FixMode.UNKNOWN:
        mode = ctx.gsa_mode
    else:
        mode = FixMode.FIX_3D if alt is not None else FixMode.FIX_2D
    return _fix(
        s,
        st,
        ctx,
        ctx.date,
        tod,
        lat,
        lon,
        mode,
        alt_msl_m=alt,
        geoid_separation_m=_f(_get(f, 10)),
        quality=quality,
        num_satellites=sats,
        hdop=_f(f[7]),
        dgps_age_s=_f(_get(f, 12)),
        dgps_station=_i(_get(f, 13)),
    )


def _rmc(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) < 9:
        raise ParseError("RMC: too few fields")
    tod = _time_of_day_ns(f[0])
    status = f[1]
    if status not in ("A", "V", ""):
        raise ParseError(f"RMC: bad status {status!r}")
    lat = _angle(f[2], f[3], "S", 2, 90.0)
    lon = _angle(f[4], f[5], "W", 3, 180.0)
    knots = _f(f[6])
    date = _date_ddmmyy(f[8])
    var = _f(_get(f, 9))
    if var is not None and _get(f, 10) == "W":
        var = -var
    faa = _faa(_get(f, 11))
    mode = FixMode.NO_FIX if status != "A" or faa is FaaMode.NOT_VALID else _epoch_mode(ctx, tod)
    return _fix(
        s,
        st,
        ctx,
        date if date is not None else ctx.date,
        tod,
        lat,
        lon,
        mode,
        faa_mode=faa,
        speed_mps=None if knots is None else knots * _KNOT_MPS,
        track_true_deg=_f(f[7]),
        magnetic_variation_deg=var,
    )


def _gll(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) < 4:
        raise ParseError("GLL: too few fields")
    lat = _angle(f[0], f[1], "S", 2, 90.0)
    lon = _angle(f[2], f[3], "W", 3, 180.0)
    tod = _time_of_day_ns(_get(f, 4))
    status = _get(f, 5)
    faa = _faa(_get(f, 6))
    valid = status == "A" and faa is not FaaMode.NOT_VALID and lat is not None
    mode = _epoch_mode(ctx, tod) if valid else FixMode.NO_FIX
    return _fix(s, st, None, ctx.date, tod, lat, lon, mode, faa_mode=faa)


def _gns(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) < 9:
        raise ParseError("GNS: too few fields")
    tod = _time_of_day_ns(f[0])
    lat = _angle(f[1], f[2], "S", 2, 90.0)
    lon = _angle(f[3], f[4], "W", 3, 180.0)
    modes = f[5]
    faa = _faa(modes) if modes else None
    alt = _f(f[8])
    valid = lat is not None and bool(modes) and any(c not in "N" for c in modes)
    mode = (FixMode.FIX_3D if alt is not None else FixMode.FIX_2D) if valid else FixMode.NO_FIX
    return _fix(
        s,
        st,
        ctx,
        ctx.date,
        tod,
        lat,
        lon,
        mode,
        alt_msl_m=alt,
        geoid_separation_m=_f(_get(f, 9)),
        faa_mode=faa,
        num_satellites=_i(f[6]),
        hdop=_f(f[7]),
        dgps_age_s=_f(_get(f, 10)),
    )


def _vtg(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) >= 8 and _get(f, 1) == "T":
        # NMEA 3.01+: COG,T,COGmag,M,knots,N,kmh,K[,mode]
        track, track_mag, knots, kmh = _f(f[0]), _f(f[2]), _f(f[4]), _f(f[6])
        faa = _faa(_get(f, 8))
    elif len(f) >= 4 and _get(f, 1) != "T":
        # Pre-3.01: COG,COGmag,knots,kmh with no unit letters
        track, track_mag, knots, kmh = _f(f[0]), _f(f[1]), _f(f[2]), _f(f[3])
        faa = None
    else:
        raise ParseError("VTG: unrecognised layout")
    speed = knots * _KNOT_MPS if knots is not None else (kmh * _KMH_MPS if kmh else kmh)
    return [
        _GpsVelocity(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            speed_mps=speed,
            track_true_deg=track,
            track_magnetic_deg=track_mag,
            faa_mode=faa,
            talker=s.talker,
        )
    ]


def _gst(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) < 8:
        raise ParseError("GST: too few fields")
    tod = _time_of_day_ns(f[0])
    return [
        _GpsErrorEstimate(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            device_ns=_utc_ns(ctx.date, tod),
            time_of_day_ns=tod,
            rms_range_residual_m=_f(f[1]),
            std_semi_major_m=_f(f[2]),
            std_semi_minor_m=_f(f[3]),
            semi_major_orientation_deg=_f(f[4]),
            std_lat_m=_f(f[5]),
            std_lon_m=_f(f[6]),
            std_alt_m=_f(f[7]),
            talker=s.talker,
        )
    ]


def _gsa(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) < 17:
        raise ParseError("GSA: too few fields")
    sel = f[0]
    if sel not in ("A", "M", ""):
        raise ParseError(f"GSA: bad selection {sel!r}")
    m = _i(f[1])
    if m is not None and not 1 <= m <= 3:
        raise ParseError(f"GSA: bad mode {m}")
    try:
        prns = tuple(map(int, filter(None, f[2:14])))
    except ValueError:
        raise ParseError("GSA: bad PRN") from None
    return [
        _GpsDop(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            mode=_MODES[m] if m is not None else FixMode.UNKNOWN,
            automatic=None if not sel else sel == "A",
            satellites_used=prns,
            pdop=_f(f[14]),
            hdop=_f(f[15]),
            vdop=_f(f[16]),
            # NMEA 4.11 system ID; some receivers put other numbers here (ignored).
            system_id=int(f[17]) if len(f) > 17 and f[17].isdigit() else None,
            talker=s.talker,
        )
    ]


def _zda(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) < 4:
        raise ParseError("ZDA: too few fields")
    tod = _time_of_day_ns(f[0])
    day, month, year = _i(f[1]), _i(f[2]), _i(f[3])
    date = None
    if day is not None and month is not None and year is not None:
        try:
            date = _dt.date(year, month, day)
        except (ValueError, OverflowError):
            raise ParseError("ZDA: bad date") from None
    zh, zm = _i(_get(f, 4)), _i(_get(f, 5))
    if (zh is not None and abs(zh) > 23) or (zm is not None and not 0 <= zm <= 59):
        raise ParseError("ZDA: bad local zone")
    zone = None if zh is None else zh * 60 + (zm or 0) * (-1 if zh < 0 else 1)
    return [
        _GpsTime(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            device_ns=_utc_ns(date, tod),
            local_zone_offset_min=zone,
            talker=s.talker,
        )
    ]


def _single_heading(name: str, reference: HeadingReference) -> _Decoder:
    """HDT (true) and HDM (magnetic): the heading in degrees and nothing else."""

    def parse(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
        f = s.fields
        if not f:
            raise ParseError(f"{name}: too few fields")
        h = _heading_rad(_f(f[0]))
        return [
            _Heading(
                host_mono_ns=st.host_mono_ns,
                host_utc_ns=st.host_utc_ns,
                heading_rad=h,
                reference=reference,
                valid=h is not None,
                sentence=name,
                talker=s.talker,
            )
        ]

    return parse


_hdt = _single_heading("HDT", HeadingReference.TRUE)
_hdm = _single_heading("HDM", HeadingReference.MAGNETIC)


def _ths(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if len(f) < 2:
        raise ParseError("THS: too few fields")
    h = _heading_rad(_f(f[0]))
    mode = f[1]
    if mode and mode not in "AEMSV":
        raise ParseError(f"THS: bad mode {mode!r}")
    return [
        _Heading(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            heading_rad=h,
            reference=HeadingReference.TRUE,
            valid=h is not None and mode in ("A", "E", "M"),
            sentence="THS",
            talker=s.talker,
        )
    ]


def _hdg(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    # HDG: magnetic sensor heading, deviation, variation; reported as the sensor heading.
    f = s.fields
    if len(f) < 5:
        raise ParseError("HDG: too few fields")
    h = _heading_rad(_f(f[0]))
    for v, hemi in ((f[1], f[2]), (f[3], f[4])):
        _f(v)
        if hemi not in ("E", "W", ""):
            raise ParseError(f"HDG: bad hemisphere {hemi!r}")
    return [
        _Heading(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            heading_rad=h,
            reference=HeadingReference.MAGNETIC,
            valid=h is not None,
            sentence="HDG",
            talker=s.talker,
        )
    ]


def _rot(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if not f:
        raise ParseError("ROT: too few fields")
    dpm = _f(f[0])
    status = _get(f, 1)
    if status not in ("A", "V", ""):
        raise ParseError(f"ROT: bad status {status!r}")
    # ROT is degrees per minute, bow to starboard positive; YawRate is counter-clockwise.
    rate = None if dpm is None else -dpm * _DEG / 60.0
    return [
        _YawRate(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            yaw_rate_radps=rate,
            valid=rate is not None and status != "V",
            sentence="ROT",
            talker=s.talker,
        )
    ]


def _pashr(s: NmeaSentence, st: Stamp, ctx: NmeaContext) -> list[Message]:
    f = s.fields
    if not f or not f[0] or not f[0][0].isdigit():
        return []  # Ashtech POS/SAT/ATT/... subtypes: not the attitude sentence
    if len(f) < 10:
        raise ParseError("PASHR: too few fields")
    tod = _time_of_day_ns(f[0])
    h = _heading_rad(_f(f[1]))
    if f[2] not in ("T", ""):
        raise ParseError("PASHR: heading is not true")
    roll, pitch, heave = _f(f[3]), _f(f[4]), _f(f[5])
    sr, sp, sh = _f(f[6]), _f(f[7]), _f(f[8])
    dev = _utc_ns(ctx.date, tod)
    return [
        _Heading(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            device_ns=dev,
            heading_rad=h,
            valid=h is not None,
            std_rad=None if sh is None else sh * _DEG,
            sentence="PASHR",
        ),
        Attitude(
            host_mono_ns=st.host_mono_ns,
            host_utc_ns=st.host_utc_ns,
            device_ns=dev,
            roll_rad=None if roll is None else roll * _DEG,
            pitch_rad=None if pitch is None else pitch * _DEG,
            yaw_rad=h,
            heave_m=None if heave is None else -heave,  # PASHR heave is up positive
            roll_std_rad=None if sr is None else sr * _DEG,
            pitch_std_rad=None if sp is None else sp * _DEG,
            yaw_std_rad=None if sh is None else sh * _DEG,
            source="PASHR",
        ),
    ]


_DECODERS: dict[str, _Decoder] = {
    "GGA": _gga,
    "RMC": _rmc,
    "GLL": _gll,
    "GNS": _gns,
    "VTG": _vtg,
    "GST": _gst,
    "GSA": _gsa,
    "ZDA": _zda,
    "HDT": _hdt,
    "THS": _ths,
    "HDM": _hdm,
    "HDG": _hdg,
    "ROT": _rot,
    "PASHR": _pashr,
}

SUPPORTED_SENTENCES = frozenset(_DECODERS)
# Sentences whose messages read or update the context (date, GST, GSA, epoch mode).
_CONTEXT_KINDS = frozenset({"GGA", "RMC", "GLL", "GNS", "ZDA", "GST", "GSA"})


def parse_nmea(sentence: bytes, stamp: Stamp, context: NmeaContext | None = None) -> list[Message]:
    """Decode one sentence into messages ([] for valid sentences of other types).

    ``context`` supplies the date and recent GST/GSA (read, never changed); without it a
    GGA's ``device_ns`` is None. Raises ParseError on a bad sentence.
    """
    s = split_nmea(sentence)
    fn = _DECODERS.get(s.kind)
    if fn is None:
        return []
    return fn(s, stamp, context if context is not None else NmeaContext())


class NmeaDecoder(Resyncing):
    """NMEA 0183 stream decoder: frames sentences across chunks and keeps the context.

    Garbage between sentences, a ``$`` that restarts a sentence, and over-long lines are
    resynchronizations; a framed sentence that fails its checksum or field checks is an
    error. Valid sentences of types not decoded are counted in ``ignored``.
    """

    def __init__(self) -> None:
        super().__init__()
        self.context = NmeaContext()
        self.ignored: dict[str, int] = {}
        self._buf = b""
        self._dropping = False  # discarding the rest of an over-long line

    def _context(self, msgs: list[Message]) -> None:
        """Complete the messages from the context and update it, in place."""
        ctx = self.context
        for k, m in enumerate(msgs):
            if isinstance(m, GpsFix):
                tod = m.time_of_day_ns
                last = ctx.last_time_of_day_ns
                # Past midnight since the last timed sentence (a day has begun).
                crossed = tod is not None and last is not None and tod + _NS_PER_DAY // 2 < last
                if m.sentence == "RMC":
                    if m.device_ns is not None:
                        ctx.date = _EPOCH + _dt.timedelta(days=m.device_ns // _NS_PER_DAY)
                else:
                    if crossed and m.device_ns is not None:
                        # Dated from the day before: a GGA after midnight, before the RMC.
                        msgs[k] = replace(m, device_ns=m.device_ns + _NS_PER_DAY)
                    if crossed and ctx.date is not None:
                        ctx.date = ctx.date + _dt.timedelta(days=1)
                    if m.sentence in ("GGA", "GNS") and tod is not None:
                        ctx.fix_mode, ctx.fix_mode_tod_ns = m.mode, tod
                if tod is not None:
                    ctx.last_time_of_day_ns = tod
            elif isinstance(m, GpsTime):
                if m.device_ns is not None:
                    ctx.date = _EPOCH + _dt.timedelta(days=m.device_ns // _NS_PER_DAY)
                    ctx.last_time_of_day_ns = m.device_ns % _NS_PER_DAY
            elif isinstance(m, GpsErrorEstimate):
                ctx.gst = m
            elif isinstance(m, GpsDop):
                ctx.gsa_mode = m.mode
                ctx.gsa_time_of_day_ns = ctx.last_time_of_day_ns
                if m.mode is not FixMode.UNKNOWN and ctx.last_time_of_day_ns is not None:
                    ctx.fix_mode, ctx.fix_mode_tod_ns = m.mode, ctx.last_time_of_day_ns

    def _decode(
        self, line: bytes, stamp: Stamp, out: list[Message], verified: bool = False
    ) -> None:
        # ``verified``: framing, checksum and characters were checked in bulk (_verify).
        st = self.stats
        try:
            s = _tag(line[1:-3].decode("ascii")) if verified else split_nmea(line)
        except ParseError as e:
            st.count_error(str(e))
            return
        fn = _DECODERS.get(s.kind)
        if fn is None:
            self.ignored[s.kind] = self.ignored.get(s.kind, 0) + 1
            return
        try:
            msgs = fn(s, stamp, self.context)
        except ParseError:
            st.count_error(f"{s.kind} field")
            return
        if not msgs:
            self.ignored[s.kind] = self.ignored.get(s.kind, 0) + 1
            return
        if s.kind in _CONTEXT_KINDS:
            self._context(msgs)
        st.frames += 1
        out += msgs

    def _skip_between(self, seg: bytes) -> None:
        # Line ends between sentences are not garbage; only the other bytes count.
        ends = seg.count(b"\r") + seg.count(b"\n")
        if ends < len(seg):
            self._skip(len(seg) - ends)

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        self.stats.bytes_in += len(data)
        buf = self._buf + data if self._buf else data
        out: list[Message] = []
        cut = buf.rfind(b"\n")
        if cut < 0 or self._dropping:
            self._buf = self._scan(buf, stamp, out)
            return out
        # Fast path, line by line: a line that is exactly one sentence (one start character,
        # at its beginning; no CR inside; not over-long) needs none of the resync rules;
        # any other line goes through the general scanner, with the same outcome as if the
        # whole buffer had.
        limit = MAX_SENTENCE_BYTES + 2
        decode = self._decode
        lines = buf[:cut].split(b"\n")
        simple: list[bytes | None] = []
        for line in lines:
            s = line[:-1] if line[-1:] == b"\r" else line
            if (
                s[:1] == b"$"
                and len(s) <= limit
                and s.count(b"$") == 1
                and b"!" not in s
                and b"\r" not in s
            ):
                simple.append(s)
            else:
                simple.append(None)
        verified = _verify(simple) if len(lines) >= _BATCH_MIN_LINES else None
        for i, line in enumerate(lines):
            one = simple[i]
            if one is not None:
                self._garbage = False
                decode(one, stamp, out, verified is not None and verified[i])
            elif line:
                rest = self._scan(line + b"\n", stamp, out)
                assert not rest  # a terminated line is always consumed
        self._buf = self._scan(buf[cut + 1 :], stamp, out)
        return out

    def _scan(self, buf: bytes, stamp: Stamp, out: list[Message]) -> bytes:
        """The general framer: resync rules for starts, ends, garbage and long lines.
        Returns the unfinished tail."""
        pos = 0
        n = len(buf)
        while pos < n:
            if self._dropping:
                # Inside an over-long line: discard up to its end or the next start.
                end = _find_end(buf, pos)
                nxt = _find_start(buf, pos, end if end >= 0 else n)
                stop = nxt if nxt >= 0 else (end if end >= 0 else n)
                self.stats.skipped_bytes += stop - pos
                pos = stop
                if stop < n:
                    self._dropping = False
                continue
            start = _find_start(buf, pos)
            if start < 0:
                self._skip_between(buf[pos:])
                pos = n
                break
            if start > pos:
                self._skip_between(buf[pos:start])
                pos = start
            end = _find_end(buf, pos + 1)
            nxt = _find_start(buf, pos + 1, end if end >= 0 else n)
            if nxt >= 0:
                # A new sentence start before the line end: the first one was cut short.
                self._garbage = False
                self._skip(nxt - pos)
                pos = nxt
                continue
            if end < 0:
                if n - pos > MAX_SENTENCE_BYTES + 2:
                    self._garbage = False
                    self._skip(n - pos)
                    self._dropping = True
                    pos = n
                break
            self._garbage = False
            if end - pos > MAX_SENTENCE_BYTES + 2:
                self._skip(end - pos)
                pos = end
                continue
            self._decode(buf[pos:end], stamp, out)
            pos = end
        return buf[pos:]

    def flush(self, stamp: Stamp) -> list[Message]:
        """A last sentence without its line end is decoded if it is complete."""
        out: list[Message] = []
        rest = self._buf
        self._buf = b""
        self._dropping = False
        if rest:
            self._decode(rest, stamp, out)
        return out


def _verify(lines: list[bytes | None]) -> list[bool]:
    """Checks of split_nmea done for many sentences at once (numpy): length, ``*HH`` at the
    end, printable ASCII body, checksum. False means "check it the slow way" (which then
    names the error)."""
    idx = [
        i
        for i, s in enumerate(lines)
        if s is not None and 6 <= len(s) <= MAX_SENTENCE_BYTES and s[-3] == 0x2A
    ]
    ok = [False] * len(lines)
    if not idx:
        return ok
    bodies = [lines[i][1:-3] for i in idx]  # type: ignore[index]
    arr = np.frombuffer(b"".join(bodies), np.uint8)
    starts = np.zeros(len(bodies), dtype=np.int64)
    np.cumsum([len(b) for b in bodies[:-1]], out=starts[1:])
    xors = np.bitwise_xor.reduceat(arr, starts).tolist()
    bad = np.logical_or.reduceat((arr < 0x20) | (arr > 0x7E), starts).tolist()
    for k, i in enumerate(idx):
        want = _HEX_BYTE.get(lines[i][-2:])  # type: ignore[index]
        ok[i] = want is not None and want == xors[k] and not bad[k]
    return ok


_START = re.compile(rb"[$!]")
_END = re.compile(rb"[\r\n]")


def _find_start(buf: bytes, pos: int, end: int | None = None) -> int:
    m = _START.search(buf, pos) if end is None else _START.search(buf, pos, end)
    return m.start() if m else -1


def _find_end(buf: bytes, pos: int) -> int:
    m = _END.search(buf, pos)
    return m.start() if m else -1
