"""``cslam-hil decode`` and ``cslam-hil emulate``: as commands (subprocess) and on every
shared capture (in-process, to stay within the time budget)."""

from __future__ import annotations

import asyncio
import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from cslam_drivers.captures import load_capture
from cslam_drivers.mavlink import iter_tlog
from cslam_drivers.transport import EmulatorOptions, PtyEmulator, SerialStream
from cslam_hil.cli.main import main

TIMEOUT_S = 60


def cslam_hil() -> str:
    exe = shutil.which("cslam-hil", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail("the cslam-hil console script is not installed next to this Python")
    return exe


def json_lines(text: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in text.splitlines()]


def without_stamps(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [
        {k: v for k, v in r.items() if k not in ("host_mono_ns", "host_utc_ns", "sensor")}
        for r in rows
    ]


def test_decode_nmea_prints_fixes_and_a_summary(shared_data: Path) -> None:
    path = shared_data / "nmea_gpsd_logs" / "ac12.log"
    out = subprocess.run(
        [cslam_hil(), "decode", "--format", "nmea", str(path)],
        capture_output=True,
        text=True,
        check=True,
        timeout=TIMEOUT_S,
    )
    rows = json_lines(out.stdout)
    gga = next(r for r in rows if r["type"] == "GpsFix" and r["sentence"] == "GGA")
    # The log's first GGA: $GPGGA,193221.00,2037.72792,N,08704.08478,W,1,04,1.7,-30.4,M,-13.9,M,,
    line = next(x for x in path.read_text().splitlines() if "GGA" in x and x.startswith("$"))
    f = line.split(",")
    lat = int(f[2][:2]) + float(f[2][2:]) / 60.0
    lon = -(int(f[4][:3]) + float(f[4][3:]) / 60.0)
    assert gga["lat_deg"] == pytest.approx(lat, abs=1e-9)
    assert gga["lon_deg"] == pytest.approx(lon, abs=1e-9)
    assert gga["alt_msl_m"] == pytest.approx(float(f[9]))
    assert gga["num_satellites"] == int(f[7])
    assert set(gga) >= {"type", "host_mono_ns", "host_utc_ns", "device_ns", "sensor", "quality"}
    summary = out.stderr.strip().splitlines()[-1]
    assert f"{len(rows)} messages" in summary
    assert "frames" in summary
    assert "errors" in summary
    assert "resyncs" in summary


def test_decode_tlog_gives_the_autopilot_messages_with_logged_times(
    shared_data: Path, tmp_path: Path
) -> None:
    # The first 5000 records of the ArduSub log (the whole file is read in the MAVLink tests).
    records = list(iter_tlog((shared_data / "mavlink" / "ardusub" / "small.tlog").read_bytes()))
    records = records[:5000]
    path = tmp_path / "head.tlog"
    path.write_bytes(b"".join(struct.pack(">Q", r.time_us) + r.data for r in records))
    mav = apm.MAVLink(None)
    names: dict[str, int] = {}
    for r in records:
        try:
            name = mav.decode(bytearray(r.data)).get_type()
        except apm.MAVError:
            continue
        names[name] = names.get(name, 0) + 1
    out = subprocess.run(
        [cslam_hil(), "decode", "-f", "tlog", str(path)],
        capture_output=True,
        text=True,
        check=True,
        timeout=TIMEOUT_S,
    )
    rows = json_lines(out.stdout)
    types: dict[str, int] = {}
    for r in rows:
        types[r["type"]] = types.get(r["type"], 0) + 1
    # Counts by pymavlink's decoder of the same frames.
    assert types["GpsFix"] == names["GPS_RAW_INT"] + names["GPS_INPUT"]
    assert types["Attitude"] == names["ATTITUDE"] + names["AHRS2"]
    assert types["GlobalPosition"] == names["GLOBAL_POSITION_INT"]
    assert types["GpsFix"] > 100
    # Host times are the tlog's: its first record is 1683220541055000 us.
    assert rows[0]["host_utc_ns"] == 1_683_220_541_055_000_000
    assert f"{sum(names.values())} frames" in out.stderr


def test_decode_rejects_an_unknown_format(tmp_path: Path) -> None:
    f = tmp_path / "x.log"
    f.write_bytes(b"x")
    out = subprocess.run(
        [cslam_hil(), "decode", "-f", "nope", str(f)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2
    assert "unknown format 'nope'" in out.stderr
    assert "tlog" in out.stderr


def _emulate(args: list[str]) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [cslam_hil(), "emulate", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    where = proc.stdout.readline().strip()
    if not where:
        proc.kill()
        pytest.fail(f"emulate printed nothing: {proc.communicate(timeout=10)[1]}")
    return proc, where


def _decode_file(fmt: str, path: Path, capsys: pytest.CaptureFixture[str]) -> list[dict[str, Any]]:
    """What ``decode`` prints for the file (in-process: the command itself is tested above)."""
    assert main(["decode", "-f", fmt, str(path)]) == 0
    return without_stamps(json_lines(capsys.readouterr().out))


@pytest.mark.parametrize(
    ("fmt", "rel"),
    [
        ("nmea", "nmea_gpsd_logs/ac12.log"),
        ("pd0", "rdi_pd0/ooi_moored_adcp/ADCP_CCE1T_20.000"),
    ],
)
def test_emulate_into_a_pty_read_back_by_decode(
    shared_data: Path, fmt: str, rel: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = shared_data / rel
    expected = _decode_file(fmt, path, capsys)
    assert expected
    emu, where = _emulate(["-f", fmt, str(path), "--pty", "--rate", "0"])
    try:
        kind, device = where.split()
        assert kind == "pty"
        assert device.startswith("/dev/")
        live = subprocess.run(
            [cslam_hil(), "decode", "-f", fmt, device, "--idle-timeout", "1.5"],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
        assert emu.wait(timeout=TIMEOUT_S) == 0
    finally:
        emu.kill()
        emu.communicate()
    assert live.returncode == 0, live.stderr
    assert without_stamps(json_lines(live.stdout)) == expected
    assert "messages" in live.stderr


def test_emulate_tcp_server_read_back_by_decode(
    shared_data: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = shared_data / "nmea_gpsd_logs" / "quectel-L70.log"
    expected = _decode_file("nmea", path, capsys)
    assert expected
    emu, where = _emulate(["-f", "nmea", str(path), "--tcp", "0", "--rate", "0"])
    try:
        kind, address = where.split()
        assert kind == "tcp"
        live = subprocess.run(
            [cslam_hil(), "decode", "-f", "nmea", f"tcp://{address}", "--idle-timeout", "5"],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
        assert emu.wait(timeout=TIMEOUT_S) == 0
    finally:
        emu.kill()
        emu.communicate()
    assert live.returncode == 0, live.stderr
    assert without_stamps(json_lines(live.stdout)) == expected


# --- every shared capture ------------------------------------------------------------


def shared_captures(root: Path) -> list[tuple[str, Path]]:
    out = [("nmea", p) for p in sorted((root / "nmea_gpsd_logs").glob("*.log"))]
    out.append(("nmea", root / "mavlink" / "ardusub" / "nmea_log.txt"))
    for folder in sorted((root / "rdi_pd0").iterdir()):
        if folder.is_dir():
            out += [("pd0", p) for p in sorted(folder.iterdir()) if p.suffix.lower() != ".yml"]
    out.append(("kvh", root / "kvh_fog_1750" / "kvh_direct_imu_delta.log"))
    out += [("cola-b", p) for p in sorted((root / "sick_cola").glob("*.json"))]
    out += [("velodyne", p) for p in sorted((root / "velodyne_pcap").glob("*.pcap"))]
    out.append(("tlog", root / "mavlink" / "ardusub" / "small.tlog"))
    out.append(("tlog", root / "mavlink" / "pymavlink" / "capture.mavlink"))
    return out


# Captures in which nothing decodes, and why.
NOTHING_TO_DECODE = {
    "capture.mavlink": "its writer cut every frame short; pymavlink reads none either",
}


@pytest.mark.cpu_bound  # only computes: runs in the parallel pass
def test_decode_works_on_every_shared_capture(
    shared_data: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    captures = shared_captures(shared_data)
    assert len(captures) > 100
    for fmt, path in captures:
        assert main(["decode", "-f", fmt, str(path)]) == 0, path
        out, err = capsys.readouterr()
        rows = json_lines(out)
        assert all("type" in r for r in rows)
        assert f"{len(rows)} messages" in err.splitlines()[-1], path
        if path.name in NOTHING_TO_DECODE:
            assert rows == []
        elif path.suffix != ".log" or fmt != "nmea" or rows:
            # gpsd logs of binary protocols (SiRF, u-blox, AIS) hold no NMEA we decode.
            assert rows, f"{path}: nothing decoded"


def test_emulate_replays_every_shared_capture_byte_exact(shared_data: Path) -> None:
    """Every capture goes through a pty emulator and comes out as the same bytes."""

    async def replay(fmt: str, path: Path) -> tuple[bytes, bytes]:
        capture = load_capture(fmt, path)
        # The reader has every byte before the play ends: no need to linger at the end.
        emu_opts = EmulatorOptions(rate=None)
        async with PtyEmulator(capture, emu_opts, reader_settle_s=0.01, drain_quiet_s=0.0) as emu:
            assert isinstance(emu, PtyEmulator)
            stream = SerialStream(emu.path)
            await stream.open()
            play = asyncio.ensure_future(emu.run())
            got = bytearray()
            while len(got) < capture.total_bytes:
                got += await asyncio.wait_for(stream.read(), TIMEOUT_S)
            await asyncio.wait_for(play, TIMEOUT_S)
            await stream.close()
        return bytes(got), capture.data()

    async def all_captures() -> int:
        n = 0
        for fmt, path in shared_captures(shared_data):
            got, sent = await replay(fmt, path)
            assert got == sent, path
            n += 1
        return n

    assert asyncio.run(all_captures()) > 100
