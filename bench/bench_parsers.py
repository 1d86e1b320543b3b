"""Parse speed against the reference parsers, measured in the same run, at equal content.

NMEA: every checksum-valid GGA/RMC/VTG/GLL/GSA/GST/ZDA/HDT/ROT sentence of the shared gpsd
logs that all three parsers accept, parsed by our stream decoder (framing included), by
pynmea2 and by pynmeagps. Each side yields the same typed values per sentence (positions in
degrees, speeds in m/s, times, DOPs, PRNs, heading, rate of turn); the values are compared
before timing, so no side is timed doing less.

PD0: the shared PD0 files dolfyn can read, decoded whole by our decoder and by
``dolfyn.read``; velocities (m/s, NaN where bad), correlation, echo intensity and percent
good are compared ensemble by ensemble before timing.

Run: ``make bench`` or ``.venv/bin/python bench/bench_parsers.py [--repeat N]``.
Needs the ``bench`` extra (pynmea2, pynmeagps, dolfyn).
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import os
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from cslam_drivers.dvl.pd0 import BAD_VELOCITY, Pd0Decoder
from cslam_drivers.framing import ParseError
from cslam_drivers.gps.protocol import NmeaDecoder, split_nmea
from cslam_hil.messages import (
    GpsDop,
    GpsErrorEstimate,
    GpsFix,
    GpsTime,
    GpsVelocity,
    Heading,
    Message,
    Pd0Ensemble,
    Stamp,
    YawRate,
)

STAMP = Stamp(host_mono_ns=0, host_utc_ns=0)
KNOT = 1852.0 / 3600.0
KINDS = ("GGA", "RMC", "VTG", "GLL", "GSA", "GST", "ZDA", "HDT", "ROT")
SHARED = Path(
    os.environ.get("CSLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)


# --- NMEA: the content each side yields, as comparable tuples ------------------------------


def _tod_s(t: Any) -> float | None:
    if t is None or t == "":
        return None
    return round(t.hour * 3600 + t.minute * 60 + t.second + t.microsecond / 1e6, 3)


def _ours(kind: str, m: Message) -> tuple[Any, ...]:
    if isinstance(m, GpsFix):
        tod = None if m.time_of_day_ns is None else round(m.time_of_day_ns / 1e9, 3)
        if kind == "GGA":
            return (tod, m.lat_deg, m.lon_deg, m.alt_msl_m, m.num_satellites, m.hdop)
        if kind == "RMC":
            return (tod, m.lat_deg, m.lon_deg, m.speed_mps, m.track_true_deg)
        return (tod, m.lat_deg, m.lon_deg)
    if isinstance(m, GpsVelocity):
        return (m.track_true_deg, m.speed_mps)
    if isinstance(m, GpsDop):
        return (int(m.mode), m.satellites_used, m.pdop, m.hdop, m.vdop)
    if isinstance(m, GpsErrorEstimate):
        tod = None if m.time_of_day_ns is None else round(m.time_of_day_ns / 1e9, 3)
        return (tod, m.std_lat_m, m.std_lon_m, m.std_alt_m)
    if isinstance(m, GpsTime):
        return (None if m.device_ns is None else m.device_ns // 10_000_000,)
    if isinstance(m, Heading):
        return (None if m.heading_rad is None else math.degrees(m.heading_rad),)
    if isinstance(m, YawRate):
        return (None if m.yaw_rate_radps is None else -math.degrees(m.yaw_rate_radps) * 60,)
    raise TypeError(type(m))


def _num(x: Any) -> float | None:
    return None if x is None or x == "" else float(x)


def _int(x: Any) -> int | None:
    return None if x is None or x == "" else int(x)


def _zda_cs(year: Any, month: Any, day: Any, t: Any) -> int | None:
    if "" in (year, month, day) or t in (None, ""):
        return None
    d = dt.datetime(int(year), int(month), int(day), t.hour, t.minute, t.second, tzinfo=dt.UTC)
    return int(d.timestamp()) * 100 + t.microsecond // 10_000


def _pynmea2(kind: str, m: Any) -> tuple[Any, ...]:
    if kind == "GGA":
        lat = m.latitude if m.lat else None
        lon = m.longitude if m.lon else None
        return (
            _tod_s(m.timestamp),
            lat,
            lon,
            _num(m.altitude),
            _int(m.num_sats),
            _num(m.horizontal_dil),
        )
    if kind == "RMC":
        spd = _num(m.spd_over_grnd)
        return (
            _tod_s(m.timestamp),
            m.latitude if m.lat else None,
            m.longitude if m.lon else None,
            None if spd is None else spd * KNOT,
            _num(m.true_course),
        )
    if kind == "GLL":
        return (_tod_s(m.timestamp), m.latitude if m.lat else None, m.longitude if m.lon else None)
    if kind == "VTG":
        kts = _num(m.spd_over_grnd_kts)
        return (_num(m.true_track), None if kts is None else kts * KNOT)
    if kind == "GSA":
        prns = tuple(
            int(getattr(m, f"sv_id{i:02d}")) for i in range(1, 13) if getattr(m, f"sv_id{i:02d}")
        )
        return (int(m.mode_fix_type), prns, _num(m.pdop), _num(m.hdop), _num(m.vdop))
    if kind == "GST":
        return (
            _tod_s(m.timestamp),
            _num(m.std_dev_latitude),
            _num(m.std_dev_longitude),
            _num(m.std_dev_altitude),
        )
    if kind == "ZDA":
        return (_zda_cs(m.year, m.month, m.day, m.timestamp),)
    if kind == "HDT":
        return (_num(m.heading),)
    if kind == "ROT":
        return (_num(m.rate_of_turn),)
    raise KeyError(kind)


def _pynmeagps(kind: str, m: Any) -> tuple[Any, ...]:
    def ll(v: Any) -> float | None:
        return None if v == "" else float(v)

    if kind == "GGA":
        return (_tod_s(m.time), ll(m.lat), ll(m.lon), _num(m.alt), _int(m.numSV), _num(m.HDOP))
    if kind == "RMC":
        spd = _num(m.spd)
        return (
            _tod_s(m.time),
            ll(m.lat),
            ll(m.lon),
            None if spd is None else spd * KNOT,
            _num(m.cog),
        )
    if kind == "GLL":
        return (_tod_s(m.time), ll(m.lat), ll(m.lon))
    if kind == "VTG":
        kts = _num(m.sogn)
        return (_num(m.cogt), None if kts is None else kts * KNOT)
    if kind == "GSA":
        prns = tuple(
            int(getattr(m, f"svid_{i:02d}"))
            for i in range(1, 13)
            if getattr(m, f"svid_{i:02d}") != ""
        )
        return (int(m.navMode), prns, _num(m.PDOP), _num(m.HDOP), _num(m.VDOP))
    if kind == "GST":
        return (_tod_s(m.time), _num(m.stdLat), _num(m.stdLong), _num(m.stdAlt))
    if kind == "ZDA":
        return (_zda_cs(m.year, m.month, m.day, m.time),)
    if kind == "HDT":
        return (_num(m.heading),)
    if kind == "ROT":
        return (_num(m.rot),)
    raise KeyError(kind)


def _same(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if isinstance(x, float) or isinstance(y, float):
            if x is None or y is None or not math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-7):
                return False
        elif x != y:
            return False
    return True


def nmea_corpus() -> tuple[list[bytes], list[str], int]:
    """Sentences of the decoded kinds that all three parsers accept with equal content."""
    import pynmea2
    from pynmeagps import NMEAReader

    lines, kinds, dropped = [], [], 0
    for log in sorted((SHARED / "nmea_gpsd_logs").glob("*.log")):
        for line in log.read_bytes().splitlines():
            if not line.startswith(b"$"):
                continue
            try:
                kind = split_nmea(line).kind
            except ParseError:
                continue
            if kind not in KINDS:
                continue
            try:
                dec = NmeaDecoder()
                ours = [m for m in dec.feed(line + b"\r\n", STAMP) if not isinstance(m, str)]
                a = _ours(kind, ours[0])
                b = _pynmea2(kind, pynmea2.parse(line.decode(), check=True))
                c = _pynmeagps(kind, NMEAReader.parse(line))
            except Exception:  # a peer rejects it (or we do): not comparable
                dropped += 1
                continue
            if not (_same(a, b) and _same(a, c)):
                dropped += 1
                continue
            lines.append(line)
            kinds.append(kind)
    return lines, kinds, dropped


def bench_nmea(repeat: int) -> list[tuple[str, str, float, float]]:
    import pynmea2
    from pynmeagps import NMEAReader

    lines, kinds, dropped = nmea_corpus()
    stream = b"".join(line + b"\r\n" for line in lines)
    pairs = list(zip(kinds, lines, strict=True))

    def ours() -> list[tuple[Any, ...]]:
        dec = NmeaDecoder()
        msgs = dec.feed(stream, STAMP)
        return [_ours(k, m) for k, m in zip(kinds, msgs, strict=True)]

    def peer_pynmea2() -> list[tuple[Any, ...]]:
        return [_pynmea2(k, pynmea2.parse(line.decode(), check=True)) for k, line in pairs]

    def peer_pynmeagps() -> list[tuple[Any, ...]]:
        return [_pynmeagps(k, NMEAReader.parse(line)) for k, line in pairs]

    reference = ours()
    for name, fn in (("pynmea2", peer_pynmea2), ("pynmeagps", peer_pynmeagps)):
        got = fn()
        if len(got) != len(reference) or not all(map(_same, reference, got)):
            raise SystemExit(f"{name} decodes the corpus differently: not comparable")
    print(f"NMEA corpus: {len(lines)} sentences of {', '.join(KINDS)} ({dropped} left out: a peer")
    print("  rejects them or decodes them differently); equal content checked before timing")
    rows = []
    t_ours = _best(ours, repeat)
    for name, fn in (("pynmea2", peer_pynmea2), ("pynmeagps", peer_pynmeagps)):
        rows.append(("NMEA", name, t_ours, _best(fn, repeat)))
    return _rate_rows(rows, len(lines), "sentences")


# --- PD0 -------------------------------------------------------------------------------


def _import_dolfyn() -> Any:
    # dolfyn 1.3.0 (the latest release) still uses names numpy 2 and scipy 1.14 removed;
    # alias them to their current equivalents so it can run here.
    import scipy.integrate

    if not hasattr(np, "RankWarning"):
        np.RankWarning = np.exceptions.RankWarning  # type: ignore[attr-defined]
    if not hasattr(np, "NaN"):
        np.NaN = np.nan  # type: ignore[attr-defined]
    if not hasattr(scipy.integrate, "cumtrapz"):
        scipy.integrate.cumtrapz = scipy.integrate.cumulative_trapezoid  # type: ignore[attr-defined]
    import dolfyn

    return dolfyn


def _dolfyn_read(dolfyn: Any, path: Path) -> Any:
    with warnings.catch_warnings(), open(os.devnull, "w") as null:
        warnings.simplefilter("ignore")
        import contextlib

        with contextlib.redirect_stdout(null):
            return dolfyn.read(str(path))


def bench_pd0(repeat: int) -> list[tuple[str, str, float, float]]:
    dolfyn = _import_dolfyn()
    rows = []
    files = sorted(
        p for p in (SHARED / "rdi_pd0").rglob("*") if p.suffix.lower() in (".pd0", ".000")
    )
    for path in files:
        if "orrupted" in path.name:
            continue
        try:
            ds = _dolfyn_read(dolfyn, path)
        except Exception as e:  # dolfyn cannot read this firmware's files
            print(f"PD0 {path.name}: dolfyn cannot read it ({type(e).__name__}); skipped")
            continue
        data = path.read_bytes()

        def ours(data: bytes = data) -> list[Message]:
            dec = Pd0Decoder(velocities=False)
            return dec.feed(data, STAMP) + dec.flush(STAMP)

        ens = {m.variable.ensemble_number: m for m in ours() if isinstance(m, Pd0Ensemble)}
        numbers = [int(n) for n in ds["number"].values]
        for i, n in enumerate(numbers):
            e = ens[n]
            assert e.velocity_mm_s is not None
            assert e.correlation is not None
            vel = np.where(e.velocity_mm_s == BAD_VELOCITY, np.nan, e.velocity_mm_s / 1000.0)
            np.testing.assert_allclose(
                ds["vel"].values[:, :, i], vel.T, rtol=0, atol=1e-6
            )  # float32
            np.testing.assert_array_equal(ds["corr"].values[:, :, i], e.correlation.T)
            np.testing.assert_array_equal(ds["amp"].values[:, :, i], e.echo_intensity.T)
            np.testing.assert_array_equal(ds["prcnt_gd"].values[:, :, i], e.percent_good.T)
        extra = len(ens) - len(numbers)
        note = f" (dolfyn returns {len(numbers)} of {len(ens)} ensembles)" if extra else ""
        print(f"PD0 {path.name}: {len(numbers)} ensembles equal in vel/corr/amp/prcnt_gd{note}")
        t_ours = _best(ours, repeat)
        t_peer = _best(lambda path=path: _dolfyn_read(dolfyn, path), repeat)
        rows.append((f"PD0 {path.name}", "dolfyn", t_ours, t_peer))
    return rows


# --- table -----------------------------------------------------------------------------


def _best(fn: Callable[[], object], repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _rate_rows(
    rows: Iterable[tuple[str, str, float, float]], n: int, unit: str
) -> list[tuple[str, str, float, float]]:
    out = list(rows)
    for what, peer, t_ours, t_peer in out:
        print(f"  {what}: ours {n / t_ours:,.0f} {unit}/s, {peer} {n / t_peer:,.0f} {unit}/s")
    return out


def main() -> None:
    try:
        import dolfyn  # noqa: F401
    except ImportError:
        pass
    except Exception:  # dolfyn 1.3 fails on import with numpy 2; _import_dolfyn fixes it
        pass
    for peer in ("pynmea2", "pynmeagps", "scipy"):
        try:
            __import__(peer)
        except ImportError:
            raise SystemExit(f"{peer} is missing: pip install -e '.[bench]'") from None
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per measurement (best kept)")
    args = parser.parse_args()
    rows = bench_nmea(args.repeat) + bench_pd0(args.repeat)
    print()
    print(f"{'workload':34s} {'peer':10s} {'ours ms':>9s} {'peer ms':>9s} {'speed-up':>9s}")
    worst: dict[str, float] = {}
    for what, peer, t_ours, t_peer in rows:
        ratio = t_peer / t_ours
        group = what.split()[0]
        worst[group] = min(worst.get(group, math.inf), ratio)
        print(f"{what:34s} {peer:10s} {t_ours * 1e3:9.2f} {t_peer * 1e3:9.2f} {ratio:8.1f}x")
    print()
    for group, ratio in worst.items():
        verdict = "meets" if ratio >= 2.0 else "MISSES"
        print(f"{group}: speed-up over the faster peer {ratio:.1f}x ({verdict} the 2x target)")


if __name__ == "__main__":
    main()
