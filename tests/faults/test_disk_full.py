"""``cslam-hil run`` and ``cslam-hil fusion-node`` with their MCAP directory on a real, tiny,
full filesystem (a tmpfs mounted in a private mount namespace, ``unshare``): the daemon keeps
sending HEARTBEAT and estimates to the autopilot, the node keeps fusing and sending origins
to the boat; both say that the recording failed (the daemon on STATUSTEXT, both on stderr,
then ``/log`` and ``/health``) and go on recording in a new segment when space returns, or
in the spill directory.

On main the daemon's first failed write ended its tick task (HEARTBEAT and estimates
stopped for good, nothing was said until SIGTERM); the node's ended it or its recording.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import signal
import socket
import time
from pathlib import Path
from typing import Any

import pytest
from faults_helpers import (
    boat_toml,
    free_udp_port,
    namespaces_unavailable,
    on_a_full_disk,
    sensor_streams,
)
from link_helpers import node_toml
from pymavlink.dialects.v20 import common as mavlink2
from runtime_helpers import boat_config, run_on_emulators

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.config.schema import BoatConfig
from cslam_hil.recording import read_messages
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.sim import emulated_boat as eb

RUN_S = 4.5
TMPFS_KIB = 512
FREE_KIB = 40  # beside the ballast: the metadata (24 kB: the configuration) and a few chunks


_WHY_NOT = namespaces_unavailable()
pytestmark = pytest.mark.skipif(_WHY_NOT is not None, reason=str(_WHY_NOT))


def _config(tmp_path: Path, ports: dict[str, str], mount: Path, udp: int, spill: str) -> Path:
    return boat_toml(
        tmp_path / "boat.toml",
        ports,
        3,
        "full",
        "[outputs]",
        "pose_rate_hz = 10.0",
        "[outputs.mcap]",
        f'directory = "{mount}"',
        *([f'spill_directory = "{spill}"'] if spill else []),
        "chunk_size_kib = 8",
        "flush_interval_s = 0.2",
        "[outputs.mavlink]",
        "enabled = true",
        f'url = "udpout:127.0.0.1:{udp}"',
        'mode = "odometry"',
    )


def _run_on_a_full_disk(
    tmp_path: Path, free_space: bool, spill: str = ""
) -> tuple[int, str, list[tuple[float, object]], Path]:
    """The daemon as a process whose MCAP directory is a full tmpfs (space freed once it
    said the recording failed, or never); returns its exit code, stderr, the MAVLink
    messages it sent with their arrival times, and where its segments were copied to."""
    streams = sensor_streams(RUN_S, 5)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.setblocking(False)
    mount = tmp_path / "mnt"
    mount.mkdir()
    kept = tmp_path / "kept"
    kept.mkdir()
    trigger = tmp_path / "free-the-space"
    got: list[tuple[float, object]] = []
    parser = mavlink2.MAVLink(None)

    async def scenario() -> tuple[int, str]:
        emus = {
            n: PtyEmulator(Capture.from_timed(c), EmulatorOptions()) for n, c in streams.items()
        }
        for e in emus.values():
            await e.start()
        cfg = _config(
            tmp_path, {n: e.path for n, e in emus.items()}, mount, listener.getsockname()[1], spill
        )
        command = f"run --config {cfg} --mcap {mount}/full.mcap --duration {RUN_S}"
        trig = trigger if free_space else None
        proc = await asyncio.create_subprocess_exec(
            *on_a_full_disk(mount, TMPFS_KIB, FREE_KIB, trig, kept, command),
            stderr=asyncio.subprocess.PIPE,
        )
        players = [asyncio.create_task(e.run()) for e in emus.values()]
        err = asyncio.create_task(proc.stderr.read())  # type: ignore[union-attr]
        while proc.returncode is None:
            try:
                data = listener.recv(65536)
            except BlockingIOError:
                await asyncio.sleep(0.01)
                continue
            now = time.monotonic()
            for m in parser.parse_buffer(data) or []:
                got.append((now, m))
                if m.get_type() == "STATUSTEXT" and m.text.startswith("recording failed"):
                    trigger.touch()
        code = await proc.wait()
        stderr = (await err).decode()
        for p in players:
            p.cancel()
        await asyncio.gather(*players, return_exceptions=True)
        for e in emus.values():
            await e.close()
        return code, stderr

    code, stderr = asyncio.run(scenario())
    listener.close()
    return code, stderr, got, kept


def _of_type(got: list[tuple[float, object]], kind: str) -> list[tuple[float, object]]:
    return [(t, m) for t, m in got if m.get_type() == kind]  # type: ignore[attr-defined]


def _check_navigation_went_on(got: list[tuple[float, object]], stderr: str) -> float:
    """HEARTBEAT without a gap and estimates after the failure; returns its time."""
    beats = [t for t, _ in _of_type(got, "HEARTBEAT")]
    assert len(beats) >= RUN_S - 1
    assert max(b - a for a, b in itertools.pairwise(beats)) < 1.6
    texts = [(t, m.text) for t, m in _of_type(got, "STATUSTEXT")]  # type: ignore[attr-defined]
    failed = [t for t, text in texts if text.startswith("recording failed")]
    assert failed, texts
    assert "recording failed: No space left on device; navigation goes on" in stderr
    odometry_after = [t for t, _ in _of_type(got, "ODOMETRY") if t > failed[0] + 1.0]
    assert len(odometry_after) > 10
    assert beats[-1] > failed[0] + 2.0
    return failed[0]


def test_space_returns_and_recording_goes_on_in_a_new_segment(tmp_path: Path) -> None:
    code, stderr, got, kept = _run_on_a_full_disk(tmp_path, free_space=True)
    assert code == 0, stderr
    failed_at = _check_navigation_went_on(got, stderr)
    texts = [(t, m.text) for t, m in _of_type(got, "STATUSTEXT")]  # type: ignore[attr-defined]
    resumed = [t for t, text in texts if text.startswith("recording resumed")]
    assert resumed
    assert resumed[0] > failed_at
    assert "recording resumed: full.2.mcap" in stderr

    # The broken first file is readable up to its last flush; the second is complete and
    # says what was lost in between.
    first, first_report = read_messages(kept / "full.mcap")
    assert not first_report.complete
    assert any(m.topic == "/raw/gps" for m in first)
    second, second_report = read_messages(kept / "full.2.mcap")
    assert second_report.complete
    assert sum(m.topic == "/estimate" for m in second) > 10
    health = [json.loads(m.data) for m in second if m.topic == "/health"]
    rec = health[-1]["recording"]
    assert rec["state"] == "recording"
    assert rec["segments"] == 2
    assert rec["faults"] == 1
    assert rec["lost_messages"] > 0


def test_a_disk_that_stays_full_spills_to_the_second_directory(tmp_path: Path) -> None:
    spill = tmp_path / "spill"
    code, stderr, got, kept = _run_on_a_full_disk(tmp_path, free_space=False, spill=str(spill))
    assert code == 0, stderr
    _check_navigation_went_on(got, stderr)
    assert not (kept / "full.2.mcap").exists()
    messages, report = read_messages(spill / "full.2.mcap")
    assert report.complete
    assert sum(m.topic == "/estimate" for m in messages) > 10
    assert "recording resumed: full.2.mcap" in stderr


# --- the fusion node ---------------------------------------------------------------------

NODE_MAX_S = 40.0  # the boat's longest run: it stops once the node did what it must
NODE_FREE_KIB = 24
KEY = bytes(range(1, 33))


def _linked_boat(tmp_path: Path, ports: dict[str, str], port: int, key_file: Path) -> BoatConfig:
    return boat_config(
        tmp_path,
        ports,
        {
            # Sub-maps close by policy too (every 0.7 s), between the node's requests.
            "submap": {"max_duration_s": 0.7, "max_distance_m": 0.0, "max_features": 0},
            "link": {
                "enabled": True,
                "url": f"udpout:127.0.0.1:{port}",
                "key_file": str(key_file),
                "ack_timeout_s": 0.2,
                "rate_bytes_per_s": 100000.0,
            },
        },
    )


def test_the_fusion_node_fuses_on_a_full_disk_and_records_again_when_space_returns(
    tmp_path: Path,
) -> None:
    """``cslam-hil fusion-node`` with its recording on a full tmpfs and a live boat: the
    node says the recording failed, keeps fusing and sending origins (the boat applies
    them), and records again in a new segment once space returns. On main the node's
    recorder raised ENOSPC: out of the node's loop, which ended the node with a traceback,
    or, in this run, out of a received sub-map's handling, after which the recording was
    over for good without a word (the file cut at its last write, exit code 0)."""
    key_file = tmp_path / "fleet.key"
    key_file.write_bytes(KEY)
    port = free_udp_port()
    mount, kept, trigger = tmp_path / "mnt", tmp_path / "kept", tmp_path / "free-the-space"
    mount.mkdir()
    kept.mkdir()
    node_cfg = tmp_path / "node.toml"
    node_cfg.write_text(
        node_toml(
            port,
            key_file,
            mount,
            "chunk_size_kib = 8",
            "flush_interval_s = 0.2",
            'compression = "none"',
        )
    )
    streams = sensor_streams(NODE_MAX_S, 6, eb.BoatTrack(speed_mps=1.0, yaw_rate_radps=0.05))
    lines: list[str] = []
    origins_at: dict[str, int] = {}  # the boat's origins when the node said ...

    async def scenario() -> tuple[int, Daemon]:
        command = f"fusion-node --config {node_cfg} --mcap {mount}/node.mcap"
        node = await asyncio.create_subprocess_exec(
            *on_a_full_disk(mount, TMPFS_KIB, NODE_FREE_KIB, trigger, kept, command),
            stderr=asyncio.subprocess.PIPE,
        )
        assert node.stderr is not None
        started = await asyncio.wait_for(node.stderr.readline(), timeout=60.0)
        assert b"fusing testboat every 1.0 s" in started, started
        emus = {
            n: PtyEmulator(Capture.from_timed(c), EmulatorOptions()) for n, c in streams.items()
        }
        for e in emus.values():
            await e.start()
        cfg = _linked_boat(tmp_path, {n: e.path for n, e in emus.items()}, port, key_file)
        daemon = Daemon(cfg, mcap_path=tmp_path / "boat.mcap")

        def origins() -> int:
            assert daemon.link is not None
            return daemon.link.stats.origins_applied + daemon.link.stats.origins_stale

        async def read_node_stderr() -> None:
            assert node.stderr is not None
            while line := (await node.stderr.readline()).decode():
                lines.append(line)
                for said in ("recording failed", "recording resumed"):
                    if said in line:
                        origins_at.setdefault(said, origins())
                if "recording failed" in line:
                    trigger.touch()

        async def until_fused_after_the_resume(daemon: Daemon, run: asyncio.Task[Any]) -> None:
            # The boat runs until it got two origins after the failure and one after the
            # resume (a fusion recorded in the new segment), then both stop.
            while not run.done() and not (
                "recording resumed" in origins_at
                and origins() >= origins_at["recording failed"] + 2
                and origins() > origins_at["recording resumed"]
            ):
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.3)  # the fusion's records reach the node's file
            daemon.stop()

        reader = asyncio.create_task(read_node_stderr())
        await run_on_emulators(daemon, emus, NODE_MAX_S, during=until_fused_after_the_resume)
        node.send_signal(signal.SIGTERM)
        code = await asyncio.wait_for(node.wait(), timeout=30.0)
        await reader
        return code, daemon

    code, daemon = asyncio.run(scenario())
    stderr = "".join(lines)
    assert code == 0, stderr
    assert "shore: recording failed: No space left on device; fusion goes on" in stderr
    assert "shore: recording resumed: node.2.mcap" in stderr
    # The boat got origins after the node's recording failed: the node fused on.
    assert daemon.link is not None
    s = daemon.link.stats
    assert s.origins_applied + s.origins_stale >= origins_at["recording failed"] + 2, s
    first, first_report = read_messages(kept / "node.mcap")
    assert not first_report.complete
    assert any(m.topic == "/link/submap" for m in first)
    second, second_report = read_messages(kept / "node.2.mcap")
    assert second_report.complete
    assert any(m.topic == "/fusion/summary" for m in second)
    logs = [json.loads(m.data)["message"] for m in second if m.topic == "/log"]
    assert any(t.startswith("recording resumed: node.2.mcap") for t in logs), (logs, stderr)
    rec = [json.loads(m.data) for m in second if m.topic == "/health"][-1]["recording"]
    assert (rec["state"], rec["segments"], rec["faults"]) == ("recording", 2, 1)
    assert rec["lost_messages"] > 0
