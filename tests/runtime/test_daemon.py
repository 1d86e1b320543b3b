"""The daemon end to end: emulated sensors on ptys -> estimate, MCAP, exact replay, MAVLink."""

from __future__ import annotations

import asyncio
import math
import random
import socket
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from runtime_helpers import boat_config, estimates, run_on_emulators

from cslam_drivers.transport.capture import Capture
from cslam_drivers.transport.emulator import EmulatorOptions, PtyEmulator
from cslam_hil.recording import read_messages
from cslam_hil.recording.estimate_record import estimate_document
from cslam_hil.runtime.daemon import Daemon, DaemonResult
from cslam_hil.runtime.replay import replay
from cslam_hil.sim import emulated_boat as eb

DURATION_S = 3.0


async def _run_live(
    tmp_path: Path,
    streams: dict[str, list[tuple[int, bytes]]],
    extra: dict[str, object] | None = None,
    run_s: float = DURATION_S + 0.6,
    during: Callable[[Daemon, asyncio.Task[DaemonResult]], Awaitable[None]] | None = None,
) -> tuple[Daemon, Path]:
    """The daemon on emulated sensors for ``run_s``; ``during`` runs beside it once the
    sensors play (a client of its outputs)."""
    emus = {
        name: PtyEmulator(Capture.from_timed(chunks), EmulatorOptions(rate=1.0))
        for name, chunks in streams.items()
    }
    for e in emus.values():
        await e.start()
    cfg = boat_config(tmp_path, {n: e.path for n, e in emus.items()}, extra)
    path = tmp_path / "live.mcap"
    daemon = Daemon(cfg, mcap_path=path)
    await run_on_emulators(daemon, emus, run_s + 0.3, during)
    return daemon, path


def _streams(track: eb.BoatTrack, duration_s: float) -> dict[str, list[tuple[int, bytes]]]:
    return {
        "gps": eb.gps_stream(track, duration_s, rng=random.Random(4)),
        "gyro": eb.heading_stream(track, duration_s),
        "fog": eb.fog_stream(track, duration_s),
        "dvl": eb.dvl_stream(track, duration_s),
    }


def test_live_run_tracks_the_boat_and_replays_bit_identically(tmp_path: Path) -> None:
    track = eb.BoatTrack()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.setblocking(False)
    port = listener.getsockname()[1]
    extra = {
        "outputs": {
            "mcap": {"directory": str(tmp_path)},
            "pose_rate_hz": 20.0,
            "mavlink": {"enabled": True, "url": f"udpout:127.0.0.1:{port}", "mode": "odometry"},
        }
    }
    daemon, path = asyncio.run(_run_live(tmp_path, _streams(track, DURATION_S), extra))

    # --- the estimate follows the true track -------------------------------------------
    messages, report = read_messages(path)
    assert report.complete
    topics = {m.topic for m in messages}
    assert {"/raw/gps", "/raw/gyro", "/raw/fog", "/raw/dvl", "/estimate", "/pose", "/tf"} <= topics
    assert {"/gps/gps", "/sensors/fog", "/health", "/cslam/tick"} <= topics
    est = [estimate_document("protobuf", d) for d in estimates(messages)]
    assert len(est) > 40
    ltp = track.ltp()
    last = est[-1]
    # Truth at the filter's time: the first fix anchored the plane at the track's origin
    # (plus that fix's noise), so compare relative to the first estimate.
    first_fix = next(
        m.json()["fields"]
        for m in messages
        if m.topic == "/sensors/gps" and m.json()["type"] == "GpsFix"
    )
    e0, n0, _ = ltp.to_enu(first_fix["lat_deg"][0], first_fix["lon_deg"][0])
    t0 = est[0]["time_ns"]
    for e in (est[len(est) // 2], last):
        tx, ty, tyaw = track.pose((e["time_ns"] - t0) * 1e-9)
        x, y, yaw = e["pose_global"]
        assert math.hypot(x + e0 - tx, y + n0 - ty) < 1.5
        assert abs(math.remainder(yaw - tyaw, 2 * math.pi)) < math.radians(3)
    # Sensors were healthy throughout, and nothing arrived out of order beyond the policy.
    assert not last["degraded"]
    assert daemon.core.stats.late_dropped == 0

    # --- MAVLink: ODOMETRY in the frames ArduPilot accepts, and a HEARTBEAT --------------
    parser = mavlink2.MAVLink(None)
    got: dict[str, list[object]] = {}
    while True:
        try:
            data = listener.recv(4096)
        except BlockingIOError:
            break
        for msg in parser.parse_buffer(data) or []:
            got.setdefault(msg.get_type(), []).append(msg)
    listener.close()
    assert "HEARTBEAT" in got
    odo = got["ODOMETRY"][-1]
    assert odo.frame_id == 20
    assert odo.child_frame_id == 12
    assert odo.get_srcSystem() == 7
    assert odo.get_srcComponent() == 197
    # NED: x north, y east; yaw clockwise from north.
    x, y, yaw = last["pose_global"]
    assert odo.x == pytest.approx(y, abs=0.5)
    assert odo.y == pytest.approx(x, abs=0.5)
    qw, qz = odo.q[0], odo.q[3]
    assert math.remainder(2 * math.atan2(qz, qw) - (math.pi / 2 - yaw), 2 * math.pi) == (
        pytest.approx(0.0, abs=0.05)
    )
    assert odo.pose_covariance[0] > 0  # north variance
    # ODOMETRY at the pose rate (20 Hz timer) at least, plus the updates' publications.
    assert len(got["ODOMETRY"]) >= 0.8 * 20 * DURATION_S
    # The autopilot's EKF origin: the frame's, here the first fix, in degE7.
    origin = got["SET_GPS_GLOBAL_ORIGIN"][0]
    assert origin.target_system == 1
    assert (origin.latitude, origin.longitude) == (
        round(first_fix["lat_deg"][0] * 1e7),
        round(first_fix["lon_deg"][0] * 1e7),
    )

    # --- exact replay ----------------------------------------------------------------------
    out = tmp_path / "replayed.mcap"
    result = replay(path, out)
    assert result.report.complete
    replayed, _ = read_messages(out)
    live_est, new_est = estimates(messages), estimates(replayed)
    assert len(new_est) == len(live_est)
    assert new_est == live_est  # byte for byte: same floats
    # Covariance is sane: positive definite 3x3.
    cov = np.array(last["covariance_pose"]).reshape(3, 3)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
