"""The autopilot without GNSS: the frame origin, TIMESYNC answers and GPS_INPUT, over real
UDP sockets on 127.0.0.1, decoded by pymavlink and checked against the message definitions
and what ArduPilot does with them (AP_GPS_MAV, GCS_MAVLINK's origin and TIMESYNC handlers).
"""

from __future__ import annotations

import asyncio
import datetime as dt
import itertools
import math
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from test_daemon import _run_live, _streams

from cslam_hil.config import (
    GpsInputConfig,
    MavlinkOriginConfig,
    MavlinkOutputConfig,
    parse_config,
)
from cslam_hil.messages import EstimateOut
from cslam_hil.runtime.autopilot_session import wanted_frames
from cslam_hil.runtime.daemon import Daemon, DaemonResult
from cslam_hil.runtime.geodesy import LocalTangentPlane
from cslam_hil.runtime.gps_input import gps_week_time
from cslam_hil.runtime.mavlink_out import Z_VARIANCE_M2, MavlinkOutput
from cslam_hil.sim import emulated_boat as eb

PLANE = LocalTangentPlane(43.2951, 5.3745)  # a harbour's frame origin
AUTOPILOT_SYS = 1


class Autopilot:
    """The autopilot's end of the UDP link (as mavlink-router's endpoint would be)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, srcSystem=AUTOPILOT_SYS, srcComponent=1)
        self.parser = mavlink2.MAVLink(None)
        self.peer: tuple[str, int] | None = None
        self.got: list[Any] = []

    def drain(self) -> list[Any]:
        new = []
        while True:
            try:
                data, self.peer = self.sock.recvfrom(4096)
            except BlockingIOError:
                break
            new += self.parser.parse_buffer(data) or []
        self.got += new
        return new

    def send(self, msg: Any) -> None:
        assert self.peer is not None
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def close(self) -> None:
        self.sock.close()

    def of(self, kind: str) -> list[Any]:
        return [m for m in self.got if m.get_type() == kind]


def _est(t_s: float, **kw: Any) -> EstimateOut:
    t_ns = round(t_s * 1e9)
    base: dict[str, Any] = {
        "time_ns": t_ns,
        "host_utc_ns": 1_780_000_000 * 10**9 + t_ns + 3_000_000,
        "host_mono_ns": t_ns + 3_000_000,  # published 3 ms after the measurement
        "pose": (120.0, -45.0, math.radians(30.0)),
        "covariance": (4.0, 1.2, 0.01, 1.2, 1.0, -0.02, 0.01, -0.02, 0.003),
        "velocity_body_mps": (2.0, 0.25),
        "yaw_rate_radps": 0.01,
        "degraded": False,
        "submap": 0,
        "trigger_sensor": "",
        "trigger_mono_ns": None,
    }
    base.update(kw)
    return EstimateOut(**base)


def test_frame_filter_keeps_only_the_wanted_ids_across_splits() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [
        mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav),
        mav.timesync_encode(0, 77).pack(mav),
        mav.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav),
        mav.gps_global_origin_encode(1, 2, 3).pack(mav),
    ]
    stream = b"\x00junk" + b"".join(frames)
    buf = bytearray()
    kept: list[bytes] = []
    for i in range(0, len(stream), 7):  # a serial port's arbitrary chunks
        buf += stream[i : i + 7]
        kept += wanted_frames(buf)
    assert kept == [frames[1], frames[3]]
    assert not buf


def test_origin_until_confirmed_then_refresh_and_timesync_answered() -> None:
    ap = Autopilot()
    cfg = MavlinkOutputConfig(
        enabled=True,
        url=f"udpout:127.0.0.1:{ap.port}",
        mode="odometry",
        origin=MavlinkOriginConfig(altitude_m=2.5, set_home=True, interval_s=1.0, refresh_s=10.0),
    )
    clock_ns = [0]
    out = MavlinkOutput(cfg, 7, frame_origin=lambda: PLANE, monotonic_ns=lambda: clock_ns[0])

    async def run() -> None:
        out.attach(asyncio.get_running_loop())
        # 3 s of ticks every 10 ms on the simulated monotonic clock.
        for k in range(300):
            clock_ns[0] = k * 10_000_000
            out.tick(clock_ns[0], degraded=False)
            await asyncio.sleep(0)
        ap.drain()
        # ArduPilot's TIMESYNC request: tc1 0, ts1 its clock (+ its system id).
        clock_ns[0] = 3_000_000_000
        ap.send(ap.mav.timesync_encode(0, 123_456_789_001))
        # Someone else's answer (tc1 != 0) must not be answered.
        ap.send(ap.mav.timesync_encode(55, 66))
        # The autopilot reports the origin it took (GCS_MAVLINK::set_ekf_origin).
        ap.send(ap.mav.gps_global_origin_encode(round(43.2951e7), round(5.3745e7), 2500))
        ap.send(
            ap.mav.home_position_encode(
                round(43.2951e7), round(5.3745e7), 2500, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
            )
        )
        for _ in range(50):
            await asyncio.sleep(0.01)
            if out.session.stats.home_confirmed:
                break
        for k in range(301, 3000):  # 27 s more
            clock_ns[0] = k * 10_000_000
            out.tick(clock_ns[0], degraded=False)
        await asyncio.sleep(0.05)
        ap.drain()

    asyncio.run(run())
    out.close()
    ap.close()

    origins = ap.of("SET_GPS_GLOBAL_ORIGIN")
    homes = ap.of("SET_HOME_POSITION")
    o = origins[0]
    # Units of common.xml: degE7, mm above MSL; the target is the autopilot.
    assert (o.target_system, o.latitude, o.longitude, o.altitude) == (1, 432951000, 53745000, 2500)
    assert o.get_srcSystem() == 7
    assert o.get_srcComponent() == 197
    h = homes[0]
    assert (h.latitude, h.longitude, h.altitude) == (432951000, 53745000, 2500)
    assert list(h.q) == [1.0, 0.0, 0.0, 0.0]
    assert (h.x, h.y, h.z) == (0.0, 0.0, 0.0)
    # 1 Hz before the confirmation (t = 0, 1, 2 s, then 3 s), at refresh_s = 10 s after it:
    # 3.0 + 10 -> 13, 23 s: 6 in 30 s.
    assert out.session.stats.origin_confirmed
    assert out.session.stats.home_confirmed
    assert len(origins) == len(homes) == 6
    answers = ap.of("TIMESYNC")
    assert len(answers) == 1
    assert answers[0].ts1 == 123_456_789_001
    assert answers[0].tc1 == 3_000_000_000  # our monotonic clock, in ns
    assert out.session.stats.timesync_answered == 1
    assert len(ap.of("HEARTBEAT")) == 30  # 1 Hz


def test_gps_input_fields_rate_and_units() -> None:
    ap = Autopilot()
    cfg = MavlinkOutputConfig(
        enabled=True,
        url=f"udpout:127.0.0.1:{ap.port}",
        mode="gps_input",
        origin=MavlinkOriginConfig(altitude_m=1.5),
        gps_input=GpsInputConfig(rate_hz=5.0, dop_uere_m=2.0, satellites_visible=0),
    )
    out = MavlinkOutput(cfg, 7, frame_origin=lambda: PLANE)
    # 3 s of publications at 20 Hz with 2 ms jitter, then one degraded.
    rng = np.random.default_rng(3)
    published = [_est(10.0 + k * 0.05 + rng.uniform(-0.002, 0.002)) for k in range(60)]
    for k, e in enumerate(published):
        out.publish(e)
        out.tick(round((10.0 + k * 0.05) * 1e9), degraded=False)
    out.publish(_est(13.5, degraded=True))
    time.sleep(0.05)
    ap.drain()
    out.close()
    ap.close()
    msgs = ap.of("GPS_INPUT")
    assert not ap.of("SET_GPS_GLOBAL_ORIGIN")  # GPS_INPUT brings its own position
    assert len(msgs) == 16  # 5 Hz over 3 s, plus the degraded one
    g = msgs[0]
    est = published[0]
    # Position: the plane's inverse of (east, north), in degE7 (1 cm).
    e, n, _ = PLANE.to_enu(g.lat * 1e-7, g.lon * 1e-7)
    assert math.hypot(e - 120.0, n + 45.0) < 0.012
    assert g.alt == pytest.approx(1.5)  # MSL, m
    # Accuracy: the 1-sigma of the ellipse's major axis, the DRMS over the UERE.
    cov2 = np.array([[4.0, 1.2], [1.2, 1.0]])
    assert g.horiz_accuracy == pytest.approx(math.sqrt(np.linalg.eigvalsh(cov2)[-1]), rel=1e-6)
    assert g.hdop == pytest.approx(math.sqrt(5.0) / 2.0, rel=1e-6)
    assert g.vert_accuracy == pytest.approx(math.sqrt(Z_VARIANCE_M2))
    assert g.vdop == pytest.approx(math.sqrt(Z_VARIANCE_M2) / 2.0)
    # No vertical velocity and no speed accuracy from this filter: flagged, so ArduPilot's
    # AP_GPS_MAV leaves have_vertical_velocity / have_speed_accuracy false.
    vel_vert = mavlink2.GPS_INPUT_IGNORE_FLAG_VEL_VERT
    speed_acc = mavlink2.GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY
    assert g.ignore_flags == vel_vert | speed_acc
    # Velocity NED from the body velocity (2.0 forward, 0.25 to port) at yaw 30 deg ENU.
    psi = math.radians(30.0)
    assert g.vn == pytest.approx(2.0 * math.sin(psi) + 0.25 * math.cos(psi), rel=1e-6)
    assert g.ve == pytest.approx(2.0 * math.cos(psi) - 0.25 * math.sin(psi), rel=1e-6)
    # Yaw: 30 deg CCW from east = 60 deg clockwise from north, in cdeg.
    assert g.yaw == 6000
    assert g.fix_type == 3
    assert msgs[-1].fix_type == 1
    # GPS time of the measurement: UTC + 18 s from 1980-01-06, in weeks and ms.
    utc = dt.datetime(1970, 1, 1, tzinfo=dt.UTC) + dt.timedelta(
        microseconds=est.time_utc_ns // 1000
    )
    gps = utc + dt.timedelta(seconds=18) - dt.datetime(1980, 1, 6, tzinfo=dt.UTC)
    assert g.time_week == gps.days // 7
    assert (
        g.time_week_ms == ((gps.days % 7) * 86_400 + gps.seconds) * 1000 + gps.microseconds // 1000
    )
    assert g.time_usec == est.time_utc_ns // 1000
    assert g.satellites_visible == 0
    assert g.gps_id == 0


@pytest.mark.parametrize(
    ("psi_deg", "want_cd"), [(90.0, 36000), (0.0, 9000), (180.0, 27000), (-90.0, 18000)]
)
def test_gps_input_yaw_north_is_36000(psi_deg: float, want_cd: int) -> None:
    # common.xml: "zero means not available, use 36000 for north".
    ap = Autopilot()
    cfg = MavlinkOutputConfig(enabled=True, url=f"udpout:127.0.0.1:{ap.port}", mode="gps_input")
    out = MavlinkOutput(cfg, 7, frame_origin=lambda: PLANE)
    out.publish(_est(1.0, pose=(0.0, 0.0, math.radians(psi_deg))))
    time.sleep(0.02)
    ap.drain()
    out.close()
    ap.close()
    assert ap.of("GPS_INPUT")[0].yaw == want_cd


def test_gps_week_rollover_free_counting() -> None:
    # 2017-01-01T00:00:00Z (the last leap second's end): GPS week 1930, day 0, 18 s in.
    t = int(dt.datetime(2017, 1, 1, tzinfo=dt.UTC).timestamp()) * 10**9
    assert gps_week_time(t, 18) == (1930, 18_000)


def test_config_refuses_bad_autopilot_and_live_values() -> None:
    data: dict[str, Any] = {
        "vehicle_id": 3,
        "outputs": {
            "mavlink": {
                "enabled": True,
                "mode": "gps_input",
                "origin": {"target_system": 0, "interval_s": 5.0, "refresh_s": 1.0},
                "gps_input": {"rate_hz": 50.0, "dop_uere_m": 0.0, "leap_seconds": 99},
            },
            "live": {"port": 70000, "backlog": 0},
        },
        "sensors": {"g": {"role": "heading", "format": "nmea", "transport": "gpsd"}},
    }
    with pytest.raises(ValueError, match="error") as info:
        parse_config(data)
    paths = {i.path for i in info.value.issues}  # type: ignore[attr-defined]
    assert {
        "outputs.mavlink.origin.target_system",
        "outputs.mavlink.origin.refresh_s",
        "outputs.mavlink.gps_input.rate_hz",
        "outputs.mavlink.gps_input.dop_uere_m",
        "outputs.mavlink.gps_input.leap_seconds",
        "outputs.mavlink.mode",  # gps_input without a geodetic origin
        "outputs.live.port",
        "outputs.live.backlog",
        "sensors.g.format",  # transport gpsd needs format gpsd_json
    } <= paths


def test_a_daemon_without_gnss_feeds_gps_input_and_answers_timesync(tmp_path: Path) -> None:
    # Gyrocompass, FOG and DVL only, the frame origin configured: the daemon dead-reckons
    # and hands the autopilot a "GPS" whose accuracy grows as the estimate's covariance does.
    track = eb.BoatTrack()
    run_s = 3.0
    streams = {k: v for k, v in _streams(track, run_s).items() if k != "gps"}
    ap = Autopilot()
    extra = {
        "frame": {
            "origin": "configured",
            "origin_lat_deg": track.lat0_deg,
            "origin_lon_deg": track.lon0_deg,
        },
        "outputs": {
            "mcap": {"directory": str(tmp_path)},
            "pose_rate_hz": 20.0,
            "mavlink": {
                "enabled": True,
                "url": f"udpout:127.0.0.1:{ap.port}",
                "mode": "gps_input",
                "origin": {"altitude_m": 0.5},
            },
        },
    }

    async def autopilot(daemon: Daemon, run: asyncio.Task[DaemonResult]) -> None:
        asked = False
        while not run.done():
            await asyncio.sleep(0.05)
            ap.drain()
            if ap.peer is not None and not asked and ap.of("GPS_INPUT"):
                ap.send(ap.mav.timesync_encode(0, 987_654_321))  # ArduPilot's request
                asked = True
        await run
        ap.drain()

    asyncio.run(_run_live(tmp_path, streams, extra, run_s, autopilot))
    ap.close()
    msgs = ap.of("GPS_INPUT")
    assert len(msgs) >= 0.8 * 5 * (run_s - 0.5)  # 5 Hz
    assert not ap.of("ODOMETRY")
    assert all(m.fix_type == 3 for m in msgs)
    plane = track.ltp()
    t0 = msgs[0].time_usec
    for m in msgs:
        e, n, _ = plane.to_enu(m.lat * 1e-7, m.lon * 1e-7)
        te, tn, _ = track.pose((m.time_usec - t0) * 1e-6)
        assert math.hypot(e - te, n - tn) < 2.0  # dead reckoning over 3 s
        assert m.alt == pytest.approx(0.5)
    # Without a position fix the covariance only grows, and the accuracy with it.
    acc = [m.horiz_accuracy for m in msgs]
    assert acc[-1] > acc[0]
    assert all(b >= a - 1e-6 for a, b in itertools.pairwise(acc))
    answers = ap.of("TIMESYNC")
    assert len(answers) == 1
    assert answers[0].ts1 == 987_654_321
    assert answers[0].tc1 > 0  # the daemon's monotonic clock, ns
