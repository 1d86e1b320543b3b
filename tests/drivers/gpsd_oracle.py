"""Compare our NMEA decoding with gpsd's regression output (``.log.chk``).

gpsd's check files interleave the NMEA sentences it read with the JSON reports it emitted.
gpsd reports a TPV at the end of its reporting cycle, holding what the sentences of that
cycle (epoch) said, so reports are matched to our messages by epoch time; ATT reports follow
the heading sentence that produced them, so they are matched to that sentence.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from cslam_drivers.gps.protocol import NmeaDecoder
from cslam_hil.messages import (
    FixMode,
    FixQuality,
    GpsFix,
    GpsTime,
    GpsVelocity,
    Heading,
    HeadingReference,
    Message,
    Stamp,
    YawRate,
)

STAMP = Stamp(host_mono_ns=0, host_utc_ns=0)
WEEK_ROLLOVER_NS = 1024 * 7 * 86_400 * 1_000_000_000


def gpsd_time_ns(text: str) -> int:
    base, _, frac = text.rstrip("Z").partition(".")
    t = dt.datetime.fromisoformat(base).replace(tzinfo=dt.UTC)
    return int(t.timestamp()) * 1_000_000_000 + int(frac.ljust(9, "0")[:9] or 0)


@dataclass
class Comparison:
    """Counts of compared fields and the disagreements found, per field."""

    compared: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    mismatches: dict[str, list[str]] = field(default_factory=lambda: defaultdict(list))
    unmatched_tpv_times: int = 0
    ambiguous_modes: int = 0
    gpsd_quality0_fixes: int = 0
    week_rollover_corrected: int = 0
    tpv: int = 0
    att: int = 0

    def check(self, name: str, ok: bool, detail: str) -> None:
        self.compared[name] += 1
        if not ok:
            self.mismatches[name].append(detail)


def gpsfake_bytes(path: Path) -> bytes:
    """A gpsd log as gpsfake feeds it: comment lines removed."""
    return b"".join(
        line for line in path.read_bytes().splitlines(keepends=True) if not line.startswith(b"#")
    )


def decode_log(path: Path) -> tuple[NmeaDecoder, list[Message]]:
    """Decode a gpsd log as gpsfake feeds it."""
    dec = NmeaDecoder()
    out: list[Message] = []
    data = gpsfake_bytes(path)
    out += dec.feed(data, STAMP)
    out += dec.flush(STAMP)
    return dec, out


def compare_log(log: Path) -> Comparison:
    """Decode ``log`` and compare it with ``log.chk``."""
    chk = Path(str(log) + ".chk")
    result = Comparison()

    # Our fixes and times by UTC epoch.
    fixes: dict[int, list[GpsFix]] = defaultdict(list)
    times: set[int] = set()
    _, messages = decode_log(log)
    for m in messages:
        if isinstance(m, GpsFix) and m.device_ns is not None:
            fixes[m.device_ns].append(m)
            times.add(m.device_ns)
        elif isinstance(m, GpsTime) and m.device_ns is not None:
            times.add(m.device_ns)

    # The sentence just before a report is the one that triggered it: heading, speed,
    # track, altitude and mode are compared with what we decoded from that sentence, since
    # gpsd fills those from other sources too (position differences, proprietary sentences).
    line_dec = NmeaDecoder()
    trigger: list[Message] = []
    for line in chk.read_text(errors="replace").splitlines():
        if not line.startswith("{"):
            if line.startswith(("$", "!")):
                trigger = line_dec.feed(line.encode() + b"\r\n", STAMP)
            continue
        report = json.loads(line)
        cls = report.get("class")
        if cls == "TPV":
            result.tpv += 1
            _compare_tpv(report, fixes, times, trigger, result)
        elif cls == "ATT":
            result.att += 1
            _compare_att(report, trigger, result)
    return result


def _close(a: float, b: float, tol: float) -> bool:
    return math.isclose(a, b, rel_tol=0.0, abs_tol=tol)


def _compare_tpv(
    report: dict[str, object],
    fixes: dict[int, list[GpsFix]],
    times: set[int],
    trigger: list[Message],
    result: Comparison,
) -> None:
    where = str(report.get("time", "?"))
    if "time" in report:
        t = gpsd_time_ns(str(report["time"]))
        if t not in times and t - WEEK_ROLLOVER_NS in times:
            # gpsd moved a receiver's date by one GPS week rollover (1024 weeks); we report
            # what the receiver said.
            result.week_rollover_corrected += 1
            return
        result.check("time", t in times, f"gpsd time {where} not among our epochs")
        # Position by epoch: gpsd's lat/lon at an epoch is what one of its sentences said.
        ours = fixes.get(t, [])
        for key, attr in (("lat", "lat_deg"), ("lon", "lon_deg")):
            values = [getattr(f, attr) for f in ours if getattr(f, attr) is not None]
            if key in report and values:
                want = float(report[key])  # type: ignore[arg-type]
                result.check(
                    key,
                    any(_close(v, want, 1e-8) for v in values),
                    f"{where}: gpsd {key}={want} ours {values}",
                )
    for m in trigger:
        if isinstance(m, GpsFix):
            _check_value(result, report, "altMSL", m.alt_msl_m, 1e-3, where)
            _check_value(result, report, "speed", m.speed_mps, 1e-3, where)
            _check_value(result, report, "track", m.track_true_deg, 1e-3, where)
            flags = {f.mode >= FixMode.FIX_2D for f in fixes.get(m.device_ns or -1, [m])}
            if len(flags) > 1:
                # Our sentences of this epoch disagree (GGA quality 0, RMC status A):
                # gpsd's one merged mode cannot match both.
                result.ambiguous_modes += 1
            elif (
                m.sentence == "GGA"
                and m.quality in (None, FixQuality.INVALID)
                and m.lat_deg is not None
            ):
                # gpsd takes the position of a GGA with quality 0 or empty as a fix (some
                # receivers send that with a good fix); NMEA 0183 says invalid, so we don't.
                result.gpsd_quality0_fixes += 1
            elif "mode" in report and m.mode is not FixMode.UNKNOWN:
                # Fix or no fix: gpsd merges the 2D/3D dimension over the whole cycle (it
                # keeps 3D from a GGA with altitude against a later per-constellation GSA).
                want_fix = int(report["mode"]) >= 2  # type: ignore[call-overload]
                result.check(
                    "mode",
                    want_fix == (m.mode >= FixMode.FIX_2D),
                    f"{where}: gpsd mode={report['mode']} ours {m.sentence} {m.mode!r}",
                )
        elif isinstance(m, GpsVelocity):
            _check_value(result, report, "speed", m.speed_mps, 1e-3, where)
            _check_value(result, report, "track", m.track_true_deg, 1e-3, where)


def _check_value(
    result: Comparison,
    report: dict[str, object],
    key: str,
    ours: float | None,
    tol: float,
    where: str,
) -> None:
    if ours is None or key not in report:
        return
    want = float(report[key])  # type: ignore[arg-type]
    result.check(key, _close(ours, want, tol), f"{where}: gpsd {key}={want} ours {ours}")


def _compare_att(report: dict[str, object], ours: list[Message], result: Comparison) -> None:
    for m in ours:
        if isinstance(m, Heading) and m.heading_rad is not None:
            key = "heading" if m.reference is HeadingReference.TRUE else "mheading"
            if key in report:
                want = float(report[key])  # type: ignore[arg-type]
                got = math.degrees(m.heading_rad)
                result.check(key, _close(got, want, 1e-3), f"gpsd {key}={want} ours {got}")
        if isinstance(m, YawRate) and m.yaw_rate_radps is not None and "rot" in report:
            want = float(report["rot"])  # type: ignore[arg-type]
            got = -math.degrees(m.yaw_rate_radps) * 60.0
            result.check("rot", _close(got, want, 1e-3), f"gpsd rot={want} ours {got}")
