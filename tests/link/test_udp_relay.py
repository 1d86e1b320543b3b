"""Real sub-maps over real UDP sockets on 127.0.0.1 through a hostile relay.

Two boats (``udpout``) each reach the fusion node (``udpin``) through their own relay that
drops, duplicates, delays (reorders) and corrupts datagrams in both directions; a third
party sends the node unsigned and wrongly signed frames posing as a boat. Every sub-map
must arrive exactly once and bit-exact (the quantized sub-map), every origin and close
request back, and every bad frame must be counted, none delivered.
"""

from __future__ import annotations

import asyncio
import random
import time
from typing import Any

import numpy as np

from cslam_hil.link.codec import CloseRequest, OriginUpdate, SubmapMessage, quantize
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.framing import TunnelFraming
from cslam_hil.link.transfer import TransferOptions, chunk_message
from cslam_hil.link.udp import UdpLink
from cslam_hil.messages import ClosedSubmap

KEY = bytes(range(100, 132))
NODE = 250
OPTS = TransferOptions(rate_bytes_per_s=300_000.0, burst_bytes=8192, ack_timeout_ns=100_000_000)


class Relay(asyncio.DatagramProtocol):
    """Forwards between one boat and the node, badly."""

    def __init__(self, node_addr: tuple[str, int], seed: int) -> None:
        self.node_addr = node_addr
        self.boat_addr: tuple[str, int] | None = None
        self.rng = random.Random(seed)
        self.transport: asyncio.DatagramTransport | None = None
        self.counts = {"dropped": 0, "duplicated": 0, "delayed": 0, "corrupted": 0}

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        src = (str(addr[0]), int(addr[1]))
        if src == self.node_addr:
            to = self.boat_addr
        else:
            self.boat_addr, to = src, self.node_addr
        if to is None:
            return
        r = self.rng.random
        if r() < 0.10:
            self.counts["dropped"] += 1
            return
        if r() < 0.05:
            self.counts["corrupted"] += 1
            b = bytearray(data)
            b[self.rng.randrange(len(b))] ^= 1 << self.rng.randrange(8)
            data = bytes(b)
        copies = 2 if r() < 0.10 else 1
        self.counts["duplicated"] += copies - 1
        loop = asyncio.get_running_loop()
        for _ in range(copies):
            if r() < 0.20:
                self.counts["delayed"] += 1
                loop.call_later(self.rng.uniform(0.0, 0.03), self._send, data, to)
            else:
                self._send(data, to)

    def _send(self, data: bytes, to: tuple[str, int]) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, to)


def _big_submap() -> ClosedSubmap:
    """A large sub-map (80 features: 466 chunks, more than one ACK bitmap covers)."""
    rng = np.random.default_rng(3)
    nf = 80
    n = 3 + 2 * nf
    A = rng.normal(size=(n, n)) * 0.1
    return ClosedSubmap(
        2, 99, 0, 10**9, (10.0, 20.0, 0.5), tuple(np.eye(3).reshape(-1) * 0.1),
        tuple(rng.normal(size=n) * 50.0), tuple((A @ A.T + np.eye(n)).reshape(-1)),
        tuple(range(nf)), "features", tuple([True] * nf), 3,
    )  # fmt: skip


def test_submaps_cross_a_lossy_duplicating_reordering_corrupting_relay(
    real_submaps: list[tuple[int, ClosedSubmap]],
) -> None:
    by_boat: dict[int, list[ClosedSubmap]] = {1: [], 2: []}
    for _, c in real_submaps:
        by_boat[c.vehicle_id].append(c)
    by_boat[2].append(_big_submap())
    sent = [c for cs in by_boat.values() for c in cs]

    async def scenario() -> tuple[list[Received], dict[int, list[Received]], Any]:
        mono, utc = time.monotonic_ns, time.time_ns
        node_got: list[Received] = []
        node = UdpLink(
            LinkEndpoint(NODE, 191, OPTS, key=KEY), "udpin:127.0.0.1:0", node_got.append, mono, utc
        )
        await node.start()
        loop = asyncio.get_running_loop()
        relays: dict[int, Relay] = {}
        boats: dict[int, UdpLink] = {}
        boat_got: dict[int, list[Received]] = {1: [], 2: []}
        for vid in (1, 2):
            transport, relay = await loop.create_datagram_endpoint(
                lambda v=vid: Relay(("127.0.0.1", node.local_port), seed=v),  # type: ignore[misc]
                local_addr=("127.0.0.1", 0),
            )
            relays[vid] = relay
            port = transport.get_extra_info("sockname")[1]
            boats[vid] = UdpLink(
                LinkEndpoint(vid, 191, OPTS, key=KEY, heartbeat_period_ns=50_000_000),
                f"udpout:127.0.0.1:{port}",
                boat_got[vid].append,
                mono,
                utc,
            )
            await boats[vid].start()
        # Someone else on the network: an unsigned and a wrongly signed "boat 1" chunk.
        chunk = chunk_message(1, 0, b"\x01forged", 115)[0]
        attacker = [
            TunnelFraming(1, 191).pack(NODE, chunk, utc()),
            TunnelFraming(1, 191, key=bytes(32)).pack(NODE, chunk, utc()),
        ]
        a_transport, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0)
        )
        for frame in attacker:
            a_transport.sendto(frame, ("127.0.0.1", node.local_port))
        for vid, cs in by_boat.items():
            for c in cs:
                boats[vid].send(NODE, SubmapMessage(c, round=c.sequence))
        # The node answers once it has heard the boats (it learns their relays' addresses).
        deadline = loop.time() + 30.0
        while len(node.routes) < 2 and loop.time() < deadline:
            await asyncio.sleep(0.01)
        for vid in (1, 2):
            node.send(vid, CloseRequest(7, utc()))
            node.send(vid, OriginUpdate(vid, 3, 7, (1.5, -2.25, 0.125), tuple(range(9))))
        while loop.time() < deadline and (
            len(node_got) < len(sent)
            or any(len(g) < 2 for g in boat_got.values())
            or node.endpoint.transfers.in_flight
            or any(b.endpoint.transfers.in_flight for b in boats.values())
        ):
            await asyncio.sleep(0.01)
        counters = {
            "node": node.endpoint.counters(),
            **{f"boat{v}": b.endpoint.counters() for v, b in boats.items()},
            "relays": {v: r.counts for v, r in relays.items()},
        }
        for b in boats.values():
            await b.close()
        await node.close()
        a_transport.close()
        for r in relays.values():
            assert r.transport is not None
            r.transport.close()
        await asyncio.sleep(0.05)  # delayed datagrams still scheduled: let them fall
        return node_got, boat_got, counters

    node_got, boat_got, counters = asyncio.run(scenario())
    print(f"\nlink counters through the relay: {counters}")
    got = {(r.source_system, r.message.submap.sequence): r for r in node_got}  # type: ignore[union-attr]
    assert len(node_got) == len(sent) == len(got)  # each once
    for c in sent:
        r = got[(c.vehicle_id, c.sequence)]
        assert r.message == SubmapMessage(quantize(c), round=c.sequence)  # bit-exact
    for vid, received in boat_got.items():
        # Two single-chunk messages: either may overtake the other on this relay.
        (close,) = [r.message for r in received if isinstance(r.message, CloseRequest)]
        (origin,) = [r.message for r in received if isinstance(r.message, OriginUpdate)]
        assert close.round == 7
        assert len(received) == 2
        assert origin == OriginUpdate(vid, 3, 7, (1.5, -2.25, 0.125), tuple(range(9)))
    node = counters["node"]
    relays = counters["relays"]
    # Boat 2's relay carries the big sub-map (~1000 datagrams): it saw every impairment.
    for what in ("dropped", "duplicated", "delayed", "corrupted"):
        assert relays[2][what] > 10, relays
    # What the relays broke is counted: corrupt frames (CRC), and the attacker's frames.
    framing = node["framing"]
    assert framing["unsigned_rejected"] >= 1
    assert framing["bad_signature"] >= 1
    broken = sum(c["framing"]["corrupt"] + c["framing"]["bad_signature"] for c in
                 (node, counters["boat1"], counters["boat2"]))  # fmt: skip
    assert broken >= sum(r["corrupted"] for r in relays.values())
    assert node["transfer"]["duplicates"] > 0
    assert counters["boat2"]["transfer"]["chunks_resent"] > 0
    assert node["transfer"]["messages_delivered"] == len(sent)
    assert node["malformed"] == 0
