"""gpsd as a source: Debian's real gpsd, fed a shared log by gpsfake, read by the daemon's
``transport = "gpsd"`` source; its fixes, headings and error estimates match what the NMEA
decoder makes of the same log.

gpsfake (package gpsd-clients) starts a private gpsd, feeds it the log through a pty and,
with ``-p``, watches it itself: it waits 1.4 s after that watch before it feeds, and our
client is in by then, so both see every report. Its printout is gpsd's own view of the
run, what our source must have seen.
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import signal
import socket
import time
from collections import defaultdict
from pathlib import Path

import pytest
from gpsd_oracle import decode_log

from cslam_drivers.gps.gpsd_json import gpsd_time_ns
from cslam_drivers.transport.gpsd import GpsdStream
from cslam_drivers.transport.tcp import TcpOptions
from cslam_hil.config import SensorConfig
from cslam_hil.messages import GpsErrorEstimate, GpsFix, Heading, HeadingReference, Message
from cslam_hil.runtime.clock import WallClock
from cslam_hil.runtime.wiring import build_source, build_transport


def _gpsfake() -> str:
    path = shutil.which("gpsfake")
    if path is None:
        reason = "gpsfake not installed (Debian package gpsd-clients; make setup installs it)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _through_gpsd(log: Path) -> tuple[list[Message], list[dict[str, object]], GpsdStream]:
    """Our source's messages and gpsfake's own reports for one run of ``log``."""
    port = _free_port()
    # Unbuffered (gpsfake is Python): its first line must come out when its client is in,
    # not when a pipe buffer fills.
    proc = await asyncio.create_subprocess_exec(
        _gpsfake(), "-1", "-p", "-q", "-P", str(port), str(log),
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        start_new_session=True,  # its own process group: gpsfake and the gpsd it started
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        reports: list[dict[str, object]] = []
        # gpsfake feeds 1.4 s after its own client's WATCH; ours must be in before that:
        # connect as soon as its gpsd listens (a WATCH of every device also covers the
        # fake one gpsfake adds).
        deadline = time.monotonic() + 20
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.02)
        cfg = SensorConfig(role="gps", format="gpsd_json", transport="gpsd", net_port=port)
        stream = build_transport("gnss", cfg)
        assert isinstance(stream, GpsdStream)
        stream.options = TcpOptions(reconnect=None)  # the run ends when gpsfake's gpsd does
        source = build_source("gnss", cfg, stream, WallClock())
        messages: list[Message] = []

        async def ours() -> None:
            async for m in source.messages():
                messages.append(m)

        async def theirs() -> None:
            assert proc.stdout is not None
            async for line in proc.stdout:
                if line.startswith(b"{"):
                    reports.append(json.loads(line))

        reader = asyncio.create_task(ours())
        await asyncio.wait_for(theirs(), 60)
        await asyncio.wait_for(proc.wait(), 20)
        await asyncio.wait_for(reader, 10)
        await source.close()
    finally:
        if proc.returncode is None:  # a failed run must not leave gpsfake and its gpsd
            os.killpg(proc.pid, signal.SIGKILL)
            await proc.wait()
    return messages, reports, stream


# Debian 12's gpsd (3.22) reports fewer epochs of these logs than the newer gpsd that wrote
# their .chk files (19 and 51): it merges cycles; what it reports is what is compared.
@pytest.mark.parametrize(("name", "least"), [("hemi.log", 5), ("quectel-L70.log", 15)])
def test_gpsd_source_agrees_with_the_nmea_path(shared_data: Path, name: str, least: int) -> None:
    log = shared_data / "nmea_gpsd_logs" / name
    messages, reports, stream = asyncio.run(_through_gpsd(log))
    assert stream.stats.connects == 1
    assert stream.stats.bytes_in > 1000

    # The position reports gpsd sent its own client reached our source, in order; gpsfake
    # ends its gpsd as soon as its own client has the last one, which may cut that last
    # cycle's (up to three reports of one epoch) on our connection.
    tpv_with_fix = [r for r in reports if r.get("class") == "TPV" and "lat" in r]
    fixes = [m for m in messages if isinstance(m, GpsFix) and m.lat_deg is not None]
    assert len(tpv_with_fix) >= least
    assert len(tpv_with_fix) - 3 <= len(fixes) <= len(tpv_with_fix)
    theirs = [(gpsd_time_ns(str(r["time"])), r["mode"]) for r in tpv_with_fix]
    assert [(f.device_ns, int(f.mode)) for f in fixes] == theirs[: len(fixes)]

    # ... and each is what the NMEA decoder read at that epoch from the same log.
    _, nmea = decode_log(log)
    by_epoch: dict[int, list[GpsFix]] = defaultdict(list)
    for m in nmea:
        if isinstance(m, GpsFix) and m.lat_deg is not None and m.device_ns is not None:
            by_epoch[m.device_ns].append(m)
    matched = 0
    for f in fixes:
        assert f.device_ns is not None
        same = by_epoch.get(f.device_ns, [])
        assert same, f"no NMEA fix at epoch {f.device_ns}"
        assert any(
            abs(n.lat_deg - f.lat_deg) < 1e-8 and abs(n.lon_deg - f.lon_deg) < 1e-8  # type: ignore[operator]
            for n in same
        )
        alts = [n.alt_msl_m for n in same if n.alt_msl_m is not None]
        if f.alt_msl_m is not None and alts:
            assert any(abs(a - f.alt_msl_m) < 1e-3 for a in alts)
        speeds = [n.speed_mps for n in same if n.speed_mps is not None]
        if f.speed_mps is not None and speeds:
            assert any(abs(s - f.speed_mps) < 1e-3 for s in speeds)
        assert f.valid
        assert f.sentence == "TPV"
        matched += 1
    assert matched == len(fixes)

    # Headings (hemi: HDT) and error estimates (quectel: GST), report for report.
    ours_hdg = [m.heading_rad for m in messages if isinstance(m, Heading)]
    nmea_hdg = [
        m.heading_rad
        for m in nmea
        if isinstance(m, Heading) and m.reference is HeadingReference.TRUE and m.heading_rad
    ]
    att = [r for r in reports if r.get("class") == "ATT" and "heading" in r]
    assert len(att) - 3 <= len(ours_hdg) <= len(att)
    if att:
        assert len(ours_hdg) >= 3
        # gpsd reports every HDT; ours came through gpsd, so they are the same sequence.
        assert ours_hdg == pytest.approx(nmea_hdg[: len(ours_hdg)], abs=1e-5)
    ours_gst = [m for m in messages if isinstance(m, GpsErrorEstimate)]
    nmea_gst = {m.time_of_day_ns: m for m in nmea if isinstance(m, GpsErrorEstimate)}
    gst = sum(1 for r in reports if r.get("class") == "GST")
    assert gst - 1 <= len(ours_gst) <= gst
    for g in ours_gst:
        n = nmea_gst[g.time_of_day_ns]
        assert (g.std_lat_m, g.std_lon_m, g.std_alt_m) == pytest.approx(
            (n.std_lat_m, n.std_lon_m, n.std_alt_m)
        )
    if name == "quectel-L70.log":
        assert ours_gst
        # gpsd reports an epoch's GST after its TPV: a fix carries the previous epoch's.
        carried = [f for f in fixes if f.std_north_m is not None]
        assert len(carried) >= len(fixes) // 2
        for f in carried:
            assert f.device_ns is not None
            before = [
                g for g in ours_gst
                if g.device_ns is not None and 0 <= f.device_ns - g.device_ns <= 1_500_000_000
            ]  # fmt: skip
            assert (f.std_north_m, f.std_east_m) in [(g.std_lat_m, g.std_lon_m) for g in before]
