"""The global map back to the boats: its bytes (strictly decoded), its transfer over real UDP
sockets on 127.0.0.1 (one in flight per boat, switchable), and what the boats record of it
(``/map/global``, outside the filter: their logs still replay bit-identically)."""

from __future__ import annotations

import asyncio
import math
import struct
import time
from collections.abc import Callable

import numpy as np
import pytest
from link_helpers import Fleets

from cslam_hil.config import ConfigError, LinkProtocolConfig, parse_node_config
from cslam_hil.link.codec import (
    GlobalMap,
    Kind,
    LinkMessage,
    OriginUpdate,
    SubmapMessage,
    decode,
    encode,
    quantize,
)
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.transfer import HEADER, TransferOptions
from cslam_hil.link.udp import UdpLink
from cslam_hil.messages import ClosedSubmap, Stamp
from cslam_hil.recording import read_messages
from cslam_hil.runtime.fusion_node import FusionNode
from cslam_hil.runtime.fusion_node_service import FusionNodeService


def _fused_map(real_submaps: list[tuple[int, ClosedSubmap]]) -> FusionNode:
    node = FusionNode({"boat1": 1, "boat2": 2})
    for seq in range(3):
        batch = {f"boat{c.vehicle_id}": quantize(c) for _, c in real_submaps if c.sequence == seq}
        node.fuse(batch, seq)
    return node


def test_global_map_bytes_round_trip_and_bad_bytes_are_refused(
    real_submaps: list[tuple[int, ClosedSubmap]],
) -> None:
    feats = _fused_map(real_submaps).global_features()
    n = len(feats)
    assert n > 10
    m = GlobalMap.from_features(7, 1_700_000_000_123_456_789, feats)
    kind, data = encode(m)
    assert kind == Kind.GLOBAL_MAP
    assert len(data) == 17 + 20 * n
    assert decode(kind, data) == m
    # The values are the node's, rounded once to float32 (what the boats display).
    for (p, P), (x, y, c) in zip(feats, m.features(), strict=True):
        assert [x, y] == [float(v) for v in p.astype(np.float32)]
        f32 = [[float(np.float32(P[i, j])) for j in (0, 1)] for i in (0, 1)]
        assert c == [f32[0], [f32[0][1], f32[1][1]]]
    assert data[0] == 1  # version
    assert struct.unpack_from("<IqI", data, 1) == (7, 1_700_000_000_123_456_789, n)
    bad = {
        "version": (b"\x02" + data[1:], "version 2"),
        "short head": (data[:10], "shorter than its 17-byte head"),
        "truncated": (data[:-1], f"global map of {n} features is {len(data)} bytes"),
        "extra": (data + b"\x00", f"got {len(data) + 1}"),
        "nan": (data[:17] + struct.pack("<f", math.nan) + data[21:], "non-finite"),
        "negative": (data[: 17 + 8 * n] + struct.pack("<f", -1.0) + data[21 + 8 * n :], "negative"),
    }
    for b, message in bad.values():
        with pytest.raises(ValueError, match=message):
            decode(Kind.GLOBAL_MAP, b)
    with pytest.raises(ValueError, match="covariances_m2 has 2 values"):
        encode(GlobalMap(1, 0, (0.0, 0.0), (1.0, 0.0)))
    with pytest.raises(ValueError, match="not finite as float32"):
        encode(GlobalMap(1, 0, (1e39, 0.0), (1.0, 0.0, 1.0)))
    with pytest.raises(ValueError, match="round must be"):
        encode(GlobalMap(-1, 0, (), ()))
    assert decode(Kind.GLOBAL_MAP, encode(GlobalMap(3, 5, (), ()))[1]) == GlobalMap(3, 5, (), ())
    # Size on the wire and time at the default rate (printed for the report).
    opts = TransferOptions()
    for k in (n, 60, 200):
        size = 17 + 20 * k
        chunks = -(-size // opts.chunk_data_bytes)
        wire = size + chunks * (HEADER.size + opts.frame_overhead_bytes)
        print(
            f"\nglobal map of {k} features: {size} B, {chunks} chunks, {wire} B on the wire, "
            f"{wire / opts.rate_bytes_per_s:.2f} s at {opts.rate_bytes_per_s:.0f} B/s"
        )


def test_node_config_switch_is_validated_by_key_path() -> None:
    base = {"vehicles": {"a": {"vehicle_id": 1}}, "link": {"require_signing": False}}
    assert parse_node_config(base).fusion.send_global_map is True
    off = parse_node_config({**base, "fusion": {"send_global_map": False}})
    assert off.fusion.send_global_map is False
    with pytest.raises(ConfigError) as info:
        parse_node_config({**base, "fusion": {"send_global_map": "yes"}})
    assert [i.path for i in info.value.issues] == ["fusion.send_global_map"]


class _Clock:
    def now(self) -> Stamp:
        return Stamp(host_mono_ns=time.monotonic_ns(), host_utc_ns=time.time_ns())

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()


async def _until(what: str, predicate: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s"
        await asyncio.sleep(0.005)


async def _node_and_boat(
    boat1: list[ClosedSubmap], send_global_map: bool
) -> tuple[FusionNodeService, list[LinkMessage]]:
    """A node and boat 1 on 127.0.0.1; the boat's sub-map 0 fused; what the boat got."""
    link = LinkProtocolConfig(
        url="udpin:127.0.0.1:0",
        require_signing=False,
        rate_bytes_per_s=20_000.0,
        burst_bytes=1024,
        ack_timeout_s=0.2,
    )
    service = FusionNodeService(
        FusionNode({}), 250, link, _Clock(), vehicles={"boat1": 1}, send_global_map=send_global_map
    )
    await service.start()
    got: list[LinkMessage] = []

    def on_message(r: Received) -> None:
        assert r.source_system == 250
        got.append(r.message)

    opts = TransferOptions(rate_bytes_per_s=20_000.0, burst_bytes=1024, ack_timeout_ns=200_000_000)
    boat = UdpLink(
        LinkEndpoint(1, 191, opts, heartbeat_period_ns=50_000_000),
        f"udpout:127.0.0.1:{service.udp.local_port}",
        on_message,
        time.monotonic_ns,
        time.time_ns,
    )
    await boat.start()
    try:
        boat.send(250, SubmapMessage(boat1[0], 1))
        await _until("sub-map 0 at the node", lambda: service.stats.submaps_received == 1)
        service.round = 1
        service.fuse_pending(111)
        if send_global_map:
            await _until("the map at the boat", lambda: any(isinstance(m, GlobalMap) for m in got))
            expected = GlobalMap.from_features(1, 111, service.node.global_features())
            assert [m for m in got if isinstance(m, GlobalMap)] == [expected]
            await _until("the map acknowledged", lambda: service.stats.global_maps_delivered == 1)
            # Two fusions back to back: the second map would overtake the first; skipped.
            for seq in (1, 2):
                service._on_message(Received(1, SubmapMessage(boat1[seq], 0)))
                service.round += 1
                service.fuse_pending(111 + seq)
            assert service.stats.global_maps_skipped == 1
            await _until("the next map", lambda: service.stats.global_maps_delivered == 2)
            maps = [m for m in got if isinstance(m, GlobalMap)]
            assert [m.round for m in maps] == [1, 2]
        else:
            await _until("the origin", lambda: any(isinstance(m, OriginUpdate) for m in got))
            await asyncio.sleep(0.2)  # time enough for a map, were one sent
        return service, got
    finally:
        await boat.close()
        await service.close()


def test_the_node_sends_the_global_map_over_udp(
    real_submaps: list[tuple[int, ClosedSubmap]],
) -> None:
    boat1 = [quantize(c) for _, c in real_submaps if c.vehicle_id == 1]
    service, got = asyncio.run(_node_and_boat(boat1, True))
    assert service.stats.global_maps_sent == 2
    assert service.stats.global_maps_failed == 0
    assert service.health()["global_maps_delivered"] == 2
    assert sum(isinstance(m, OriginUpdate) for m in got) == 3
    service, got = asyncio.run(_node_and_boat(boat1, False))
    assert [type(m) for m in got] == [OriginUpdate]
    assert service.stats.global_maps_sent == 0


def test_boats_record_the_global_map_outside_their_filter(fleets: Fleets) -> None:
    """The desk rig over UDP: each boat recorded every map it received on /map/global, the
    node's map at that fusion in float32; /estimate still replays bit-identically
    (test_network_fleet) from these very logs."""
    udp = fleets.udp
    node_health = udp.link_health["node"]
    print(
        "\nnode global maps: "
        + ", ".join(f"{k} {v}" for k, v in node_health.items() if k.startswith("global_maps"))
    )
    assert node_health["global_maps_sent"] >= 8  # 5 rounds, 2 boats, a few may be skipped
    assert node_health["global_maps_failed"] == 0
    node_maps = read_messages(udp.fusion_mcap, ["/fusion/map"])[0]
    by_time = {}
    for m in node_maps:
        d = m.json()
        by_time[d["t_ns"]] = d["features"]  # the last fusion of a round holds its map
    received = sum(udp.link_health[n]["global_maps_received"] for n in udp.mcaps)
    assert received >= node_health["global_maps_delivered"]  # an ACK follows the receipt
    for name, mcap in udp.mcaps.items():
        h = udp.link_health[name]
        assert h["global_maps_received"] >= 4
        records = read_messages(mcap, ["/map/global", "/link/in"])[0]
        scenes = [m.decoded() for m in records if m.topic == "/map/global"]
        assert len(scenes) == h["global_maps_received"]
        assert h["global_map_round"] == int(scenes[-1].entities[0].metadata[0].value)
        for scene in scenes:
            (entity,) = scene.entities
            meta = {kv.key: kv.value for kv in entity.metadata}
            feats = by_time[int(meta["fusion_utc_ns"])]
            assert len(entity.spheres) == len(feats) > 0
            assert len(entity.lines) == len(feats)  # a 2-sigma ellipse each
            for sphere, f in zip(entity.spheres, feats, strict=True):
                p = sphere.pose.position
                assert [p.x, p.y] == [
                    float(np.float32(f["x_m"])),
                    float(np.float32(f["y_m"])),
                ]
        # Not link events: /link/in holds close requests and origins only.
        kinds = {m.json()["kind"] for m in records if m.topic == "/link/in"}
        assert kinds == {"close_submap", "origin"}
