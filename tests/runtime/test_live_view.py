"""The live view: a running daemon's channels over the Foxglove WebSocket protocol, read by
a real WebSocket client (subprotocol ``foxglove.sdk.v1``: serverInfo and advertise
as JSON text, subscribe, then binary message-data frames); the same bytes as the MCAP; a
client that stops reading or vanishes does not hold the daemon up.
"""

from __future__ import annotations

import asyncio
import base64
import itertools
import json
import random
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import foxglove.messages as fm
import pytest
import websockets
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from test_daemon import _run_live, _streams

from cslam_hil.config import ConfigError, parse_node_config
from cslam_hil.recording import read_messages
from cslam_hil.recording.live import LiveServer
from cslam_hil.runtime.daemon import Daemon, DaemonResult
from cslam_hil.sim import emulated_boat as eb

SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30 speaks (the Foxglove app does)
RUN_S = 3.0
_MESSAGE_DATA = 0x01


async def _channels(ws: Any) -> dict[str, dict[str, Any]]:
    """Read the server's JSON ops until the topics we want are advertised."""
    channels: dict[str, dict[str, Any]] = {}
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        raw = await asyncio.wait_for(ws.recv(), 5.0)
        if isinstance(raw, bytes):
            continue
        op = json.loads(raw)
        if op["op"] == "advertise":
            for ch in op["channels"]:
                channels[ch["topic"]] = ch
        if {"/pose", "/estimate", "/gps/gps", "/health"} <= set(channels):
            break
    return channels


def _decoder(channel: dict[str, Any]) -> Callable[[bytes], Any]:
    """The protobuf decoder of an advertised channel (its schema is a base64
    FileDescriptorSet), by the ``mcap`` project's decoder."""
    schema = Schema(
        id=1,
        name=channel["schemaName"],
        encoding=channel["schemaEncoding"],
        data=base64.b64decode(channel["schema"]),
    )
    decoder = DecoderFactory().decoder_for(channel["encoding"], schema)
    assert decoder is not None
    return decoder


def _data(frame: bytes) -> tuple[int, int, bytes]:
    assert frame[0] == _MESSAGE_DATA
    sub, log_ns = struct.unpack_from("<IQ", frame, 1)
    return sub, log_ns, frame[13:]


def _session(tmp_path: Path) -> tuple[Daemon, Path, dict[str, Any]]:
    extra = {
        "outputs": {
            "mcap": {"directory": str(tmp_path)},
            "pose_rate_hz": 20.0,
            "live": {
                "enabled": True,
                "host": "127.0.0.1",
                "port": 0,
                "backlog": 64,
                "max_rate_hz": 0.0,  # every record, to compare with the file's
            },
        }
    }
    seen: dict[str, Any] = {"frames": {}, "stalled_subscribed": False}

    async def clients(daemon: Daemon, run: asyncio.Task[DaemonResult]) -> None:
        assert daemon.live is not None
        url = f"ws://127.0.0.1:{daemon.live.port}"

        async def reader() -> None:
            async with websockets.connect(url, subprotocols=[SUBPROTOCOL]) as ws:  # type: ignore[list-item]
                assert ws.subprotocol == SUBPROTOCOL
                channels = await _channels(ws)
                seen["channels"] = channels
                wanted = ["/pose", "/estimate", "/gps/gps", "/health", "/tf"]
                subs = [
                    {"id": i, "channelId": channels[t]["id"]}
                    for i, t in enumerate(wanted)
                    if t in channels
                ]
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                by_sub = {s["id"]: wanted[s["id"]] for s in subs}
                end = time.monotonic() + RUN_S - 1.0
                while time.monotonic() < end:
                    try:
                        raw = await asyncio.wait_for(ws.recv(), 0.5)
                    except TimeoutError:
                        continue
                    if isinstance(raw, bytes) and raw[0] == _MESSAGE_DATA:
                        sub, log_ns, payload = _data(raw)
                        seen["frames"].setdefault(by_sub[sub], []).append((log_ns, payload))

        async def stalled() -> None:
            # Subscribes to everything, then never reads again: its queue fills, the server
            # drops its oldest messages; nothing waits for it.
            ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_queue=1)  # type: ignore[list-item]
            channels = await _channels(ws)
            subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(channels.values())]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            seen["stalled_subscribed"] = True
            await asyncio.sleep(RUN_S)
            ws.transport.abort()  # and then it vanishes without a close handshake

        async def vanished() -> None:
            ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL])  # type: ignore[list-item]
            channels = await _channels(ws)
            subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(channels.values())]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            await asyncio.sleep(0.2)
            ws.transport.abort()

        for c in await asyncio.gather(reader(), stalled(), vanished(), return_exceptions=True):
            if isinstance(c, BaseException):
                raise c

    streams = _streams(eb.BoatTrack(), RUN_S)
    daemon, path = asyncio.run(_run_live(tmp_path, streams, extra, RUN_S, clients))
    return daemon, path, seen


def test_a_websocket_client_sees_the_mcap_channels_of_a_running_daemon(tmp_path: Path) -> None:
    daemon, path, seen = _session(tmp_path)
    channels = seen["channels"]
    # The recording's schemas, advertised as the MCAP registers them (the official
    # Foxglove protobuf descriptors for the views, ours for the estimate), and no raw
    # byte channels.
    pose_ch = channels["/pose"]
    assert pose_ch["schemaName"] == "foxglove.PoseInFrame"
    assert pose_ch["encoding"] == "protobuf"
    assert pose_ch["schemaEncoding"] == "protobuf"
    assert base64.b64decode(pose_ch["schema"]) == bytes(fm.PoseInFrame.get_schema().data)
    assert channels["/gps/gps"]["schemaName"] == "foxglove.LocationFix"
    assert channels["/estimate"]["schemaName"] == "cslam.Estimate"
    assert channels["/estimate"]["encoding"] == "protobuf"
    assert channels["/estimate"]["schemaEncoding"] == "protobuf"
    assert not [t for t in channels if t.startswith("/raw/")]

    # Decoded as Foxglove decodes them: from the advertised schema alone.
    frames = seen["frames"]
    poses = [_decoder(pose_ch)(p) for _, p in frames["/pose"]]
    assert len(poses) >= 20  # 20 Hz for the reading client's ~2 s
    assert poses[-1].frame_id == "enu"
    assert poses[-1].timestamp.seconds > 1_600_000_000
    assert abs(poses[-1].pose.orientation.w) <= 1.0
    estimates = [_decoder(channels["/estimate"])(p) for _, p in frames["/estimate"]]
    assert len(estimates[-1].pose_global) == 3
    assert len(estimates[-1].covariance_pose) == 9
    assert estimates[-1].covariance_pose[0] > 0.0
    assert estimates[-1].time_utc_ns > 1_600_000_000 * 10**9
    fixes = [_decoder(channels["/gps/gps"])(p) for _, p in frames["/gps/gps"]]
    assert fixes
    assert -90 <= fixes[-1].latitude <= 90
    assert fixes[-1].latitude != 0.0

    # Byte for byte what the file holds, at the same log times.
    messages, report = read_messages(path)
    assert report.complete
    for topic in ("/estimate", "/pose"):
        recorded = {(m.log_time_ns, m.data) for m in messages if m.topic == topic}
        live = frames[topic]
        assert len(live) >= 20
        assert all((t, p) in recorded for t, p in live)

    # Neither the stalled nor the vanished client held the daemon up: it published at its
    # rate throughout (20 Hz timer plus updates) and served the reading client meanwhile.
    assert seen["stalled_subscribed"]
    pose_times = [m.log_time_ns for m in messages if m.topic == "/pose"]
    assert len(pose_times) >= 0.5 * 20 * RUN_S
    # No stall: the 20 Hz timer's publications never paused for long (a blocked loop
    # would show as a gap of the time it waited).
    assert max(b - a for a, b in itertools.pairwise(pose_times)) < 250_000_000
    assert daemon.live is not None
    assert daemon.live.messages_logged > 100


def test_each_topic_is_served_at_most_max_rate_hz() -> None:
    # 100 Hz of log time on two topics for 2 s through a 10 Hz server: 20 records each
    # reach the client, the others are counted as decimated; a clock step back is served.
    server = LiveServer("127.0.0.1", 0, name="test", max_rate_hz=10.0)

    async def run() -> dict[int, list[int]]:
        ws = await websockets.connect(f"ws://127.0.0.1:{server.port}", subprotocols=[SUBPROTOCOL])  # type: ignore[list-item]
        for topic in ("/a", "/b"):
            server.write(topic, "cslam.Message", b"{}", 0)
        channels: dict[str, Any] = {}
        while len(channels) < 2:
            raw = await asyncio.wait_for(ws.recv(), 5.0)
            if isinstance(raw, str) and json.loads(raw)["op"] == "advertise":
                channels.update({c["topic"]: c for c in json.loads(raw)["channels"]})
        subs = [{"id": i, "channelId": channels[t]["id"]} for i, t in enumerate(("/a", "/b"))]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        await asyncio.sleep(0.3)
        t0 = 100_000_000_000
        for k in range(200):
            for topic in ("/a", "/b"):
                server.write(topic, "cslam.Message", b'{"k":%d}' % k, t0 + k * 10_000_000)
        server.write("/a", "cslam.Message", b'{"k":-1}', t0 - 60_000_000_000)  # UTC stepped back
        got: dict[int, list[int]] = {0: [], 1: []}
        while sum(len(v) for v in got.values()) < 41:
            raw = await asyncio.wait_for(ws.recv(), 5.0)
            if isinstance(raw, bytes):
                sub, _, payload = _data(raw)
                got[sub].append(json.loads(payload)["k"])
        await ws.close()
        return got

    got = asyncio.run(run())
    server.close()
    assert got[0] == [*range(0, 200, 10), -1]
    assert got[1] == list(range(0, 200, 10))
    assert server.decimated == 2 * 180


def test_the_fusion_node_takes_a_live_table_checked_like_the_boats() -> None:
    base = {"vehicles": {"b1": {"vehicle_id": 1}}, "link": {"require_signing": False}}
    cfg = parse_node_config({**base, "live": {"enabled": True, "port": 8766}})
    assert cfg.live.enabled
    assert cfg.live.port == 8766
    with pytest.raises(ConfigError) as info:
        parse_node_config({**base, "live": {"enabled": True, "port": 70000, "host": ""}})
    assert {i.path for i in info.value.issues} == {"live.port", "live.host"}


def test_logging_never_waits_for_a_client_that_does_not_read() -> None:
    # A client subscribed to a busy channel that never reads: 50 MB offered in 2 000
    # messages of 25 kB (a lidar view's size) must leave at memory speed, the excess
    # dropped by the server, never blocking the caller.
    server = LiveServer("127.0.0.1", 0, name="test", backlog=16)
    payload = json.dumps({"blob": "x" * 25_000}).encode()

    async def run() -> float:
        url = f"ws://127.0.0.1:{server.port}"
        ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_queue=1)  # type: ignore[list-item]
        server.write("/log", "cslam.Message", b"{}", 0)  # advertise a channel
        raw = ""
        while '"advertise"' not in raw:
            got = await asyncio.wait_for(ws.recv(), 5.0)
            raw = got if isinstance(got, str) else ""
        cid = json.loads(raw)["channels"][0]["id"]
        await ws.send(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": cid}]})
        )
        await asyncio.sleep(0.3)
        rng = random.Random(1)
        t0 = time.perf_counter()
        worst = 0.0
        for i in range(2000):
            t = time.perf_counter()
            server.write("/log", "cslam.Message", payload, i + rng.randint(0, 3))
            worst = max(worst, time.perf_counter() - t)
        total = time.perf_counter() - t0
        ws.transport.abort()
        assert total < 2.0, total
        return worst

    worst = asyncio.run(run())
    server.close()
    assert worst < 0.05  # no single call waited on the socket
