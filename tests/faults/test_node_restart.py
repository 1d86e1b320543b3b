"""The fusion node killed (SIGKILL) under a live boat and started again with ``--resume`` on
the same configuration, while an attacker on the network replays the frames the boat sent
the first node and floods the new one with garbage. The boat's sub-maps wait for the new
node and reach it in order; the new node rebuilds the global map from the killed node's
log, fuses the rest once each, answers the boat, and neither accepts nor answers the
replay; the flood is counted and limited."""

from __future__ import annotations

import asyncio
import json
import os
import random
import signal
import socket
import sys
from pathlib import Path
from typing import Any

from faults_helpers import free_udp_port, sensor_streams
from link_helpers import node_toml
from runtime_helpers import boat_config, run_on_emulators

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.recording import read_messages
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.sim import emulated_boat as eb

KEY = bytes(range(7, 39))
BOAT_MAX_S = 40.0  # the boat's longest run: it stops once both nodes did what they must


class _Tap(asyncio.DatagramProtocol):
    """Forwards between the boat and the node, keeping a copy of what the boat sent."""

    def __init__(self, node_port: int) -> None:
        self.node = ("127.0.0.1", node_port)
        self.boat: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self.from_boat: list[bytes] = []

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        assert self.transport is not None
        src = (str(addr[0]), int(addr[1]))
        if src == self.node:
            if self.boat is not None:
                self.transport.sendto(data, self.boat)
            return
        self.boat = src
        self.from_boat.append(data)
        self.transport.sendto(data, self.node)


def _fused_sequences(mcap: Path) -> list[int]:
    return [
        s
        for m in read_messages(mcap, ["/fusion/summary"])[0]
        for s in json.loads(m.data)["sequences"]
    ]


def test_a_killed_node_resumed_under_replay_and_flood(
    tmp_path: Path, fault_rng: random.Random
) -> None:
    key_file = tmp_path / "fleet.key"
    key_file.write_bytes(KEY)
    port = free_udp_port()
    logs = tmp_path / "node"
    logs.mkdir()
    cfg_path = tmp_path / "node.toml"
    cfg_path.write_text(node_toml(port, key_file, logs, "flush_interval_s = 0.2"))
    first, second = logs / "first.mcap", logs / "second.mcap"
    streams = sensor_streams(BOAT_MAX_S, 10, eb.BoatTrack(speed_mps=1.0, yaw_rate_radps=0.05))
    attacker_heard: list[bytes] = []
    flood = [fault_rng.randbytes(fault_rng.randint(1, 300)) for _ in range(1500)]

    said: list[bytes] = []  # the nodes' stderr up to their listening

    async def node(*args: str) -> asyncio.subprocess.Process:
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "cslam_hil.cli.main",
            "fusion-node",
            "--config",
            str(cfg_path),
            *args,
            stderr=asyncio.subprocess.PIPE,
        )
        assert proc.stderr is not None
        while b"fusing testboat" not in (
            line := await asyncio.wait_for(proc.stderr.readline(), timeout=60.0)
        ):
            assert line, "the node ended before it listened"
            said.append(line)
        return proc

    async def attack(captured: list[bytes]) -> None:
        """Replay what the boat sent the first node, then flood, from other addresses."""
        loop = asyncio.get_running_loop()
        replayer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        replayer.bind(("127.0.0.1", 0))
        replayer.setblocking(False)
        for data in captured:
            replayer.sendto(data, ("127.0.0.1", port))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as flooder:
            for k, junk in enumerate(flood):
                flooder.sendto(junk, ("127.0.0.1", port))
                if k % 50 == 0:
                    await asyncio.sleep(0.005)
        end = loop.time() + 1.5
        while loop.time() < end:
            try:
                attacker_heard.append(replayer.recv(4096))
            except BlockingIOError:
                await asyncio.sleep(0.02)
        replayer.close()

    async def scenario() -> tuple[Daemon, str, int]:
        proc_a = await node("--mcap", str(first))
        loop = asyncio.get_running_loop()
        tap = _Tap(port)
        relay, _ = await loop.create_datagram_endpoint(lambda: tap, local_addr=("127.0.0.1", 0))
        relay_port = relay.get_extra_info("sockname")[1]
        emus = {
            n: PtyEmulator(Capture.from_timed(c), EmulatorOptions()) for n, c in streams.items()
        }
        for e in emus.values():
            await e.start()
        cfg = boat_config(
            tmp_path,
            {n: e.path for n, e in emus.items()},
            {
                "submap": {"max_duration_s": 0.7, "max_distance_m": 0.0, "max_features": 0},
                "link": {
                    "enabled": True,
                    "url": f"udpout:127.0.0.1:{relay_port}",
                    "key_file": str(key_file),
                    "ack_timeout_s": 0.2,
                    "rate_bytes_per_s": 100000.0,
                },
            },
        )
        daemon = Daemon(cfg, mcap_path=tmp_path / "boat.mcap")
        b_err: list[bytes] = []

        def origins() -> int:
            assert daemon.link is not None
            return daemon.link.stats.origins_applied + daemon.link.stats.origins_stale

        async def until(origin_count: int, run: asyncio.Task[Any]) -> None:
            while origins() < origin_count and not run.done():
                await asyncio.sleep(0.05)

        async def restart(_: Daemon, run: asyncio.Task[Any]) -> None:
            await until(2, run)  # the first node fused twice
            os.kill(proc_a.pid, signal.SIGKILL)
            # What the first node got (frames sent while no node listens are not replays:
            # a signature cannot tell them from late ones).
            captured = list(tap.from_boat)
            await proc_a.wait()
            proc_b = await node("--mcap", str(second), "--resume", str(first))
            resumed_at = origins()
            await attack(captured)
            await until(resumed_at + 3, run)  # the new node answered the boat three times
            daemon.stop()
            proc_b.send_signal(signal.SIGTERM)
            assert proc_b.stderr is not None
            b_err.append(await proc_b.stderr.read())
            b_err.append(str(await proc_b.wait()).encode())

        await run_on_emulators(daemon, emus, BOAT_MAX_S, during=restart)
        relay.close()
        return daemon, b_err[0].decode(), int(b_err[1])

    daemon, err, code = asyncio.run(scenario())
    assert code == 0, err
    assert any(b"shore: resumed from " + bytes(first) in line for line in said), said
    # The killed node's log is read to its last flush; the new one holds every fusion,
    # the rebuilt ones and its own: each of the boat's sub-maps fused once, in order.
    before = _fused_sequences(first)
    after = _fused_sequences(second)
    assert before, "the first node fused before it was killed"
    assert after[: len(before)] == before
    assert after == list(range(len(after)))
    assert len(after) >= len(before) + 3
    # The boat applied origins of the new node (its sub-maps past those the first fused).
    origins = [
        m.json()
        for m in read_messages(tmp_path / "boat.mcap", ["/link/in"])[0]
        if m.json()["kind"] == "origin"
    ]
    assert max(o["submap"] for o in origins) > max(before) + 2
    # The replay was refused and never answered; the flood counted, mostly unread.
    assert attacker_heard == []
    health = [m.json()["link"] for m in read_messages(second, ["/health"])[0]][-1]
    assert health["framing"]["replayed"] > 0
    assert health["udp"]["rate_limited"] > len(flood) / 2
    assert daemon.link is not None
    assert daemon.link.stats.submaps_delivered >= len(after) - len(before)
