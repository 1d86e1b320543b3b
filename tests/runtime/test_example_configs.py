"""The fleet's example configurations run as daemons on emulated sensors (issue 7).

For each of ``examples/fleet/*.toml`` only the endpoints change: every serial port becomes a
real pty, the TCP sensors a server on 127.0.0.1, the UDP lidar datagrams to a free port on
127.0.0.1, the MCAP directory the test's and the MAVLink output a UDP socket the test reads.
``cslam-hil run --config FILE --duration S`` then runs as its own process while the
emulators play real captures where the format has one (SICK LMS511 CoLa-B telegrams,
Velodyne VLP-16 packets, an RDI Explorer's PD0 bottom-track ensembles) and the boat's
synthetic streams where not (dual-antenna GNSS: GGA + GST + HDT; KVH delta angles at the
configured 1000 Hz; Water Linked JSON). The recording must read back with every sensor's
raw bytes and decoded data, the estimator must have used each sensor (its counters in
``/health``), the estimate must be published (MCAP and MAVLink) near the truth, and
``cslam-hil replay`` must reproduce the live estimates byte for byte.

The boat is moored (the lidar captures are of static scenes, so their features are
re-observed from one place, as a moored boat sees its harbour).
"""

from __future__ import annotations

import asyncio
import json
import math
import random
import socket
import sys
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from cslam_drivers.captures import CaptureOptions, load_capture
from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import (
    EmulatorOptions,
    PtyEmulator,
    TcpServerEmulator,
    UdpEmulator,
)
from cslam_hil.cli.main import main
from cslam_hil.config import dump_toml, load_config, parse_config
from cslam_hil.messages import Stamp
from cslam_hil.recording import read_messages
from cslam_hil.recording.estimate_record import estimate_document
from cslam_hil.recording.rawchunk import decode_raw
from cslam_hil.runtime.wiring import build_core
from cslam_hil.sim import emulated_boat as eb

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples" / "fleet"
DURATION_S = 4.0  # daemon run time once it is up
STREAM_S = DURATION_S + 6.0  # synthetic streams outlast the run (start-up included)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _track(cfg: dict[str, Any]) -> eb.BoatTrack:
    frame = cfg["frame"]
    return eb.BoatTrack(
        lat0_deg=frame["origin_lat_deg"],
        lon0_deg=frame["origin_lon_deg"],
        speed_mps=0.0,
        yaw_rate_radps=0.0,
        yaw0_rad=0.3,
    )


def _gnss(track: eb.BoatTrack, antenna_xy_m: tuple[float, float]) -> Capture:
    """A dual-antenna receiver: GGA + GST + HDT per 10 Hz epoch, in one burst."""
    out = []
    for off, sentences in eb.gps_stream(
        track, STREAM_S, rng=random.Random(11), antenna_xy_m=antenna_xy_m
    ):
        yaw = track.pose(off / 1e9 - 0.02)[2]
        hdg = math.degrees(math.pi / 2 - yaw) % 360.0
        out.append((off, sentences + eb.nmea(f"GPHDT,{hdg:.2f},T")))
    return Capture.from_timed(out)


def _kvh(track: eb.BoatTrack, hz: float) -> Capture:
    """Frames at ``hz``, handed over ten at a time (a USB-serial adapter's bursts)."""
    frames = eb.fog_stream(track, STREAM_S, hz=hz)
    return Capture.from_timed(
        (frames[min(i + 9, len(frames) - 1)][0], b"".join(f for _, f in frames[i : i + 10]))
        for i in range(0, len(frames), 10)
    )


@dataclass
class _Rig:
    """The emulators of one boat and the config rewritten to reach them."""

    config: dict[str, Any]
    emulators: dict[str, PtyEmulator | TcpServerEmulator | UdpEmulator] = field(
        default_factory=dict
    )


async def _rig(example: Path, data: Path, logs: Path, mavlink_port: int) -> _Rig:
    cfg = tomllib.loads(example.read_text())
    track = _track(cfg)
    rig = _Rig(cfg)
    for name, s in cfg["sensors"].items():
        fmt = s["format"]
        if fmt == "nmea":
            mount = s.get("mount", {})
            capture = _gnss(track, (mount.get("x_m", 0.0), mount.get("y_m", 0.0)))
        elif fmt == "kvh":
            capture = _kvh(track, s["rate_hz"])
        elif fmt == "waterlinked":
            capture = Capture.from_timed(eb.dvl_stream(track, STREAM_S))
        elif fmt == "pd0":
            capture = load_capture(
                "pd0",
                data / "rdi_pd0" / "ooi_glider_explorer_dvl" / "LA100204.PD0",
                CaptureOptions(baud=s["baudrate"]),
            )
        elif fmt == "cola-b":
            capture = load_capture("cola-b", data / "sick_cola" / "20210301_lms511.pcapng.json")
        elif fmt == "velodyne":
            capture = load_capture(
                "velodyne", data / "velodyne_pcap" / "velodyne_vlp16_example.pcap"
            )
        else:
            raise AssertionError(f"no emulation for format {fmt!r}")
        # Recorded timing; a capture shorter than the streams loops.
        play = EmulatorOptions(rate=1.0, repeat=0 if capture.duration_ns < STREAM_S * 1e9 else 1)
        emu: PtyEmulator | TcpServerEmulator | UdpEmulator
        if s["transport"] == "serial":
            emu = PtyEmulator(capture, play)
            await emu.start()
            s["port"] = emu.path
        elif s["transport"] == "tcp":
            emu = TcpServerEmulator(capture, play, client_timeout_s=60.0)
            await emu.start()
            s["host"], s["net_port"] = "127.0.0.1", emu.port
        else:
            assert s["transport"] == "udp"
            port = _free_udp_port()
            emu = UdpEmulator(capture, port, play)
            await emu.start()
            s["host"], s["net_port"] = "127.0.0.1", port
        rig.emulators[name] = emu
    cfg["outputs"]["mcap"]["directory"] = str(logs)
    cfg["outputs"]["mavlink"]["url"] = f"udpout:127.0.0.1:{mavlink_port}"
    if cfg.get("link", {}).get("enabled"):
        # The fleet link to a local port nobody answers (no fusion node in this test).
        key = logs.parent / "fleet.key"
        key.write_bytes(bytes(range(32)))
        cfg["link"]["url"] = f"udpout:127.0.0.1:{_free_udp_port()}"
        cfg["link"]["key_file"] = str(key)
    return rig


class _MavlinkSink(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.datagrams: list[bytes] = []

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.datagrams.append(data)


@dataclass
class _Run:
    cfg: dict[str, Any]
    mcap: Path
    mavlink: list[Any]
    emulated: dict[str, int]  # chunks each emulator sent


def _run_example(example: Path, data: Path, tmp_path: Path) -> _Run:
    logs = tmp_path / "logs"

    async def scenario() -> _Run:
        loop = asyncio.get_running_loop()
        transport, sink = await loop.create_datagram_endpoint(
            _MavlinkSink, local_addr=("127.0.0.1", 0)
        )
        mav_port = transport.get_extra_info("sockname")[1]
        rig = await _rig(example, data, logs, mav_port)
        cfg_path = tmp_path / example.name
        parsed = parse_config(rig.config)
        cfg_path.write_text(dump_toml(parsed))
        assert load_config(cfg_path) == parsed
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "cslam_hil.cli.main",
            "run",
            "--config",
            str(cfg_path),
            "--duration",
            str(DURATION_S),
            stderr=asyncio.subprocess.PIPE,
        )
        players = {n: asyncio.create_task(e.run()) for n, e in rig.emulators.items()}
        _, err = await asyncio.wait_for(proc.communicate(), timeout=60.0)
        assert proc.returncode == 0, err.decode()
        # Every stream outlasts the run: the players stop with the daemon, none failed.
        for task in players.values():
            task.cancel()
        results = await asyncio.gather(*players.values(), return_exceptions=True)
        for name, r in zip(players, results, strict=True):
            assert not isinstance(r, Exception), (name, r)
        for e in rig.emulators.values():
            await e.close()
        transport.close()
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        received = [m for d in sink.datagrams for m in parser.parse_buffer(d) or []]
        mcaps = sorted(logs.glob("*.mcap"))
        assert len(mcaps) == 1, mcaps
        return _Run(
            rig.config,
            mcaps[0],
            received,
            {n: e.stats.chunks_sent for n, e in rig.emulators.items()},
        )

    return asyncio.run(scenario())


@dataclass
class _Cases:
    laser: str
    laser_format: str
    pose_message: str


CASES = {
    "boat1_velodyne.toml": _Cases("lidar", "velodyne", "ODOMETRY"),
    "boat2_sick.toml": _Cases("sick", "cola-b", "VISION_POSITION_ESTIMATE"),
}


@pytest.mark.parametrize("example", sorted(CASES))
def test_example_config_runs_logs_and_replays(
    example: str, shared_data: Path, tmp_path: Path
) -> None:
    case = CASES[example]
    run = _run_example(EXAMPLES / example, shared_data, tmp_path)
    sensors = run.cfg["sensors"]
    live, report = read_messages(run.mcap)
    assert report.complete, report.error
    topics = Counter(m.topic for m in live)
    print(f"\n{example}: emulators sent {run.emulated}")
    print(f"{example}: topics {dict(sorted(topics.items()))}")

    # Raw bytes of every sensor, as received.
    for name in sensors:
        chunks = [decode_raw(m.data) for m in live if m.topic == f"/raw/{name}"]
        data = [c for c in chunks if c[0] == "data"]
        assert data, f"no raw data from {name}"
        assert chunks[0][0] == "open", name

    # Decoded data of every sensor: batches of decoded messages, the scanner's Foxglove
    # LaserScan (a lidar's: the horizontal slice of each turn's cloud).
    for name, sc in sensors.items():
        if sc["role"] != "laser":
            assert topics[f"/sensors/{name}"] > 0, name
    scans = [m.decoded() for m in live if m.topic == f"/laser/{case.laser}"]
    assert len(scans) > 10
    if case.laser_format == "cola-b":
        # LMS511: 190 degrees at 1/6 degree.
        assert {len(s.ranges) for s in scans} == {1141}
    else:
        # The slice: 900 bins of 0.4 degrees around the sensor, some with returns.
        assert {len(s.ranges) for s in scans} == {900}
        assert all(any(math.isfinite(r) for r in s.ranges) for s in scans)
        assert scans[0].start_angle == pytest.approx(-math.pi)

    # Health: every sensor decoded messages without errors and is OK at the end.
    health = [json.loads(m.data) for m in live if m.topic == "/health"]
    assert len(health) >= 2
    last = health[-1]
    print(f"{example}: health {json.dumps(last['sensors'])}")
    print(f"{example}: estimator {json.dumps(last['estimator'])}")
    print(f"{example}: log {[m.decoded().message for m in live if m.topic == '/log']}")
    for s in last["sensors"]:
        assert s["messages"] > 0, s
        assert s["parse_errors"] == 0, s
        assert s["state"] == "ok", s
    assert not last["degraded"], last["reason"]
    by_name = {s["name"]: s for s in last["sensors"]}
    if case.laser_format == "velodyne":
        # One cloud per turn: the looped capture sweeps a turn and a third in 110 ms, so
        # two clouds per pass (18 Hz), not one per packet (754 Hz). The emulator plays the
        # 754 packets a second in real time, so on a busy machine the rate falls below 18
        # (7.3 and 8.6 Hz measured); the bound still tells turns from packets.
        assert 5.0 < by_name[case.laser]["rate_hz"] < 25.0, by_name[case.laser]

    # The estimator used every sensor.
    counters = last["estimator"]
    assert counters["anchor"]["opened"] == 1
    assert counters["gps"].get("accepted", 0) > 10, counters["gps"]
    assert counters["heading"].get("accepted", 0) > 10, counters["heading"]  # use_heading
    assert counters["velocity"].get("input", 0) > 10, counters["velocity"]
    assert counters["yaw_rate"].get("input", 0) > 100, counters["yaw_rate"]
    laser = counters["laser"]
    # Features were found, put in the map and observed again (a static scene).
    assert laser.get("initialized", 0) > 0, laser
    assert laser.get("accepted", 0) > 5 * laser["initialized"], laser

    # Estimates: anchored, published after every absolute update and at the pose rate,
    # near the moored boat (GNSS noise 0.5 m), with a map.
    est = [estimate_document(m.message_encoding, m.data) for m in live if m.topic == "/estimate"]
    triggers = Counter(e["trigger"] for e in est)
    print(
        f"{example}: {len(est)} estimates {dict(triggers)}, features "
        f"{est[-1]['num_features']}, last pose {est[-1]['pose_global']}"
    )
    assert len(est) > 20
    assert triggers[case.laser] > 10
    assert triggers["gnss"] > 10
    assert triggers[""] > 10  # the pose-rate timer
    track = _track(run.cfg)
    for e in est:
        x, y, yaw = e["pose_global"]
        assert math.hypot(x, y) < 2.5, e
        assert abs(math.remainder(yaw - track.yaw0_rad, 2 * math.pi)) < math.radians(3.0), e
    assert est[-1]["num_features"] > 0

    # MAVLink: heartbeats and one pose message per estimate, the last one equal to it.
    kinds = Counter(m.get_type() for m in run.mavlink)
    print(f"{example}: MAVLink {dict(kinds)}")
    beats = [m for m in run.mavlink if m.get_type() == "HEARTBEAT"]
    assert len(beats) >= DURATION_S - 1
    assert {(m.get_srcSystem(), m.type) for m in beats} == {(run.cfg["vehicle_id"], 18)}
    poses = [m for m in run.mavlink if m.get_type() == case.pose_message]
    assert len(poses) == len(est)
    east, north, psi = est[-1]["pose_global"]
    assert poses[-1].x == pytest.approx(north, abs=1e-4)
    assert poses[-1].y == pytest.approx(east, abs=1e-4)
    if case.pose_message == "ODOMETRY":
        w, _, _, z = poses[-1].q
        yaw_ned = 2.0 * math.atan2(z, w)
    else:
        yaw_ned = poses[-1].yaw
    assert math.remainder(yaw_ned - (math.pi / 2 - psi), 2 * math.pi) == pytest.approx(
        0.0, abs=1e-5
    )

    # Replay: the same estimates, byte for byte.
    out = tmp_path / "replayed.mcap"
    assert main(["replay", str(run.mcap), "--out", str(out)]) == 0
    replayed, _ = read_messages(out, topics=["/estimate"])
    assert [m.data for m in replayed] == [m.data for m in live if m.topic == "/estimate"]


def test_daemon_joins_velodyne_packets_into_turns(shared_data: Path) -> None:
    """Regression: the daemon's Velodyne decoder gave one cloud per packet (a 5 degree
    wedge), so the estimator sliced and updated 754 times a second on slivers."""
    capture = load_capture(
        "velodyne", shared_data / "velodyne_pcap" / "velodyne_vlp16_example.pcap"
    )
    cfg = parse_config(
        {
            "vehicle_id": 1,
            "sensors": {
                "lidar": {
                    "role": "laser",
                    "format": "velodyne",
                    "transport": "udp",
                    "net_port": 2368,
                }
            },
        }
    )
    core = build_core(cfg)
    for k, chunk in enumerate(capture):
        core.on_data("lidar", chunk.data, Stamp(chunk.offset_ns, 1_700_000_000_000_000_000 + k))
    # The 84 packets sweep 234 -> 360 -> 271 degrees: one turn ends inside the capture.
    assert len(capture) == 84
    assert core.stats.messages == 1
    assert core.health.sensors["lidar"].parse_errors == 0
