"""``cslam-hil fusion-node`` as its own process and a live boat daemon on emulated sensors,
talking over the signed link on 127.0.0.1: the boat closes sub-maps by its policy and on
the node's requests, sends every one, in order; the node fuses each once and sends back
origins, which are the fusion of what it received (recomputed here bit for bit); the boat's
log replays bit-identically with those link events. Also: the node's configuration errors
come with their key paths."""

from __future__ import annotations

import asyncio
import random
import socket
import sys
from pathlib import Path

import pytest
from link_helpers import node_toml

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.cli.main import main
from cslam_hil.config import BoatConfig, parse_config
from cslam_hil.messages import ClosedSubmap
from cslam_hil.recording import read_messages
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.runtime.fusion_node import FusionNode
from cslam_hil.runtime.replay import replay
from cslam_hil.sim import emulated_boat as eb

BOAT_S = 6.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _boat_config(tmp_path: Path, ports: dict[str, str], link: dict[str, object]) -> BoatConfig:
    roles = {
        "gps": ("gps", "nmea"),
        "gyro": ("heading", "nmea"),
        "fog": ("yaw_rate", "kvh"),
        "dvl": ("velocity", "waterlinked"),
    }
    sensors: dict[str, dict[str, object]] = {}
    for name, port in ports.items():
        role, fmt = roles[name]
        sensors[name] = {"role": role, "format": fmt, "port": port, "timeout_s": 1.0}
    sensors["fog"]["rate_hz"] = 1000.0
    return parse_config(
        {
            "vehicle_id": 7,
            "name": "testboat",
            "sensors": sensors,
            "outputs": {"mcap": {"directory": str(tmp_path)}, "pose_rate_hz": 20.0},
            # Sub-maps close by policy too (every 0.7 s), between the node's requests.
            "submap": {"max_duration_s": 0.7, "max_distance_m": 0.0, "max_features": 0},
            "link": link,
        }
    )


def test_fusion_node_process_and_a_live_boat(tmp_path: Path, key_file: Path) -> None:
    port = _free_udp_port()
    node_cfg = tmp_path / "node.toml"
    node_cfg.write_text(node_toml(port, key_file, tmp_path, first_s=2.5))
    assert main(["fusion-node", "--config", str(node_cfg), "--check"]) == 0
    node_mcap = tmp_path / "node.mcap"
    track = eb.BoatTrack(speed_mps=1.0, yaw_rate_radps=0.05)
    streams = {
        "gps": eb.gps_stream(track, BOAT_S + 2, rng=random.Random(4)),
        "gyro": eb.heading_stream(track, BOAT_S + 2),
        "fog": eb.fog_stream(track, BOAT_S + 2),
        "dvl": eb.dvl_stream(track, BOAT_S + 2),
    }

    async def scenario() -> Daemon:
        node = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "cslam_hil.cli.main",
            "fusion-node",
            "--config",
            str(node_cfg),
            "--mcap",
            str(node_mcap),
            "--duration",
            str(BOAT_S + 0.5),
            stderr=asyncio.subprocess.PIPE,
        )
        # The node's schedule starts when it is up (a loaded machine imports slowly).
        assert node.stderr is not None
        started = await asyncio.wait_for(node.stderr.readline(), timeout=60.0)
        assert b"fusing testboat every 1.0 s from 2.5 s" in started, started
        emus = {
            n: PtyEmulator(Capture.from_timed(c), EmulatorOptions(rate=1.0))
            for n, c in streams.items()
        }
        for e in emus.values():
            await e.start()
        link = {
            "enabled": True,
            "url": f"udpout:127.0.0.1:{port}",
            "key_file": str(key_file),
            "ack_timeout_s": 0.2,
            "rate_bytes_per_s": 100000.0,
        }
        cfg = _boat_config(tmp_path, {n: e.path for n, e in emus.items()}, link)
        daemon = Daemon(cfg, mcap_path=tmp_path / "boat.mcap")
        run = asyncio.create_task(daemon.run(BOAT_S))
        await asyncio.sleep(0.3)
        players = [asyncio.create_task(e.run()) for e in emus.values()]
        await run
        for p in players:
            p.cancel()
        await asyncio.gather(*players, return_exceptions=True)
        for e in emus.values():
            await e.close()
        _, err = await asyncio.wait_for(node.communicate(), timeout=30.0)
        assert node.returncode == 0, err.decode()
        print("\n" + err.decode().strip())
        return daemon

    daemon = asyncio.run(scenario())
    assert daemon.link is not None
    stats = daemon.link.stats
    print(f"boat link: {daemon.link.health()}")
    boat, _ = read_messages(tmp_path / "boat.mcap", ["/submap/closed", "/link/in"])
    closed = [m.json() for m in boat if m.topic == "/submap/closed"]
    reasons = {c["reason"] for c in closed}
    assert reasons == {"duration", "fusion"}  # by policy and on request, both sent
    assert stats.close_requests >= 2
    assert stats.submaps_queued == len(closed)
    node_log, report = read_messages(node_mcap)
    assert report.complete
    received = [m.json() for m in node_log if m.topic == "/link/submap"]
    # Every sub-map the node acknowledged, in order, none twice; the boat's last one may
    # still have been on its way when it stopped.
    seqs = [r["sequence"] for r in received]
    assert seqs == list(range(len(seqs)))
    assert len(closed) - 2 <= len(seqs) <= len(closed)
    assert stats.submaps_delivered == len(seqs)
    summaries = [m.json() for m in node_log if m.topic == "/fusion/summary"]
    assert len(summaries) >= 2
    assert any(m.topic == "/health" and "link" in m.json() for m in node_log)

    # The origins the boat got are the fusion of what the node received, bit for bit:
    # the node fuses each boat's sub-maps one at a time, in order.
    ref = FusionNode({"testboat": 7})
    expected = {}
    fused = sum(len(s["vehicles"]) for s in summaries)
    for r in received[:fused]:
        d = {k: v for k, v in r.items() if k not in ("round", "host_utc_ns")}
        c = ClosedSubmap(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
        reply = ref.fuse({"testboat": c}, 0)["testboat"]
        expected[reply.submap] = (list(reply.origin), list(reply.covariance))
    origins = [m.json() for m in boat if m.topic == "/link/in" and m.json()["kind"] == "origin"]
    assert len(origins) == stats.origins_applied + stats.origins_stale >= 2
    for o in origins:
        assert (o["origin"], o["covariance"]) == expected[o["submap"]]

    # The boat's log replays bit-identically with those link events.
    out = tmp_path / "replayed.mcap"
    replay(tmp_path / "boat.mcap", out)
    live = [m.data for m in read_messages(tmp_path / "boat.mcap", ["/estimate"])[0]]
    assert [m.data for m in read_messages(out, ["/estimate"])[0]] == live


@pytest.mark.parametrize(
    ("text", "errors"),
    [
        ("", ["vehicles: required: at least one boat to fuse", "link.key_file: required"]),
        (
            "system_id = 300\n[vehicles.a]\nvehicle_id = 1\n[vehicles.b]\nvehicle_id = 1\n"
            '[fusion]\nperiod_s = 1.0\ncollect_timeout_s = 2.0\nassociation = "x"\n'
            '[link]\nurl = "tcp:1"\nrequire_signing = false\npayload_type = 5\n',
            [
                "system_id: must be in 1..255",
                "vehicles.b.vehicle_id: 1 is also vehicles.a",
                "fusion.collect_timeout_s: must be < fusion.period_s",
                "fusion.association: got 'x', allowed values",
                "link.url: link url 'tcp:1'",
                "link.payload_type: must be a private type",
            ],
        ),
    ],
)
def test_node_config_errors_have_key_paths(
    text: str, errors: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "node.toml"
    path.write_text(text)
    assert main(["fusion-node", "--config", str(path), "--check"]) == 1
    err = capsys.readouterr().err
    for e in errors:
        assert e in err, err


def test_node_key_file_is_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    key = tmp_path / "short.key"
    key.write_bytes(b"0123")
    path = tmp_path / "node.toml"
    path.write_text(node_toml(14600, key, tmp_path))
    assert main(["fusion-node", "--config", str(path), "--check"]) == 1
    assert "link.key_file: key file" in capsys.readouterr().err
    assert main(["fusion-node", "--config", str(path), "--dump"]) == 1
