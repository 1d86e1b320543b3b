"""``cslam-hil run`` with its MCAP directory on a real, tiny, full filesystem (a tmpfs mounted
in a private mount namespace, ``unshare``): the daemon keeps sending HEARTBEAT and estimates
to the autopilot, says that the recording failed (STATUSTEXT, stderr, then ``/health``) and
goes on recording in a new segment when space returns, or in the spill directory.

On main the first failed write ended the tick task: HEARTBEAT and estimates stopped for good
and nothing was said until SIGTERM.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import random
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.recording import read_messages
from cslam_hil.sim import emulated_boat as eb

RUN_S = 4.5
TMPFS_KIB = 512
FREE_KIB = 40  # beside the ballast: the metadata (24 kB: the configuration) and a few chunks


def _namespaces_work() -> str | None:
    """Why a tmpfs cannot be mounted in a private namespace here, or None."""
    if shutil.which("unshare") is None:
        return "no unshare(1)"
    probe = subprocess.run(
        ["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode != 0:
        return f"cannot mount a tmpfs in a user namespace: {probe.stderr.strip()}"
    return None


_WHY_NOT = _namespaces_work()
pytestmark = pytest.mark.skipif(_WHY_NOT is not None, reason=str(_WHY_NOT))


def _config(tmp_path: Path, ports: dict[str, str], mount: Path, udp: int, spill: str) -> Path:
    roles = {
        "gps": ("gps", "nmea"),
        "gyro": ("heading", "nmea"),
        "dvl": ("velocity", "waterlinked"),
    }
    toml = ["vehicle_id = 3", 'name = "full"']
    for n, port in ports.items():
        role, fmt = roles[n]
        toml += [f"[sensors.{n}]", f'role = "{role}"', f'format = "{fmt}"', f'port = "{port}"']
    toml += [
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
    ]
    path = tmp_path / "boat.toml"
    path.write_text("\n".join(toml) + "\n")
    return path


def _run_on_a_full_disk(
    tmp_path: Path, free_space: bool, spill: str = ""
) -> tuple[int, str, list[tuple[float, object]], Path]:
    """The daemon as a process whose MCAP directory is a full tmpfs (space freed once it
    said the recording failed, or never); returns its exit code, stderr, the MAVLink
    messages it sent with their arrival times, and where its segments were copied to."""
    track = eb.BoatTrack()
    streams = {
        "gps": eb.gps_stream(track, RUN_S, rng=random.Random(5)),
        "gyro": eb.heading_stream(track, RUN_S),
        "dvl": eb.dvl_stream(track, RUN_S),
    }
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
        script = "\n".join(
            [
                f"mount -t tmpfs -o size={TMPFS_KIB}k tmpfs {mount} || exit 90",
                f"dd if=/dev/zero of={mount}/ballast bs=1k count={TMPFS_KIB - FREE_KIB} "
                "status=none || exit 91",
                # Space returns once the test saw the daemon say the recording failed.
                f"(while [ ! -e {trigger} ]; do sleep 0.05; done; rm {mount}/ballast) "
                "</dev/null >/dev/null 2>&1 &"
                if free_space
                else "true &",
                "waiter=$!",
                f"{sys.executable} -m cslam_hil.cli.main run --config {cfg} "
                f"--mcap {mount}/full.mcap --duration {RUN_S}",
                "code=$?",
                "kill $waiter 2>/dev/null",
                f"cp {mount}/*.mcap {kept}/ 2>/dev/null",
                "exit $code",
            ]
        )
        proc = await asyncio.create_subprocess_exec(
            "unshare", "-rm", "sh", "-c", script, stderr=asyncio.subprocess.PIPE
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
