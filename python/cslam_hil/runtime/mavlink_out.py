"""The estimate to the autopilot over MAVLink 2, and the daemon's status.

Frames (the one place that converts, as docs/architecture.md says): the estimate is ENU with a
body frame x forward, y to port (FLU); MAVLink wants a local frame with z down and a body
frame FRD. Positions go out as (north, east, 0) and the yaw as clockwise from north, which
is MAV_FRAME_LOCAL_FRD with its forward axis on north at zero yaw (ArduPilot aligns an
external navigation frame's yaw itself). ODOMETRY is sent with frame_id LOCAL_FRD (20) and
child_frame_id BODY_FRD (12), the pair ArduPilot accepts; velocities in ODOMETRY are in the
body frame (FRD), in VISION_SPEED_ESTIMATE in the local frame. Covariances are the upper
triangles (21 values) of the 6x6 (x, y, z, roll, pitch, yaw) matrices; z, roll and pitch are
not estimated by a surface craft's filter and are reported with fixed variances
(:data:`Z_VARIANCE_M2`, :data:`TILT_VARIANCE_RAD2`). ``time_usec`` is the companion's
monotonic clock in microseconds, one consistent clock as ArduPilot's jitter correction needs.

Mode ``gps_input`` sends the estimate as GPS_INPUT instead (runtime/gps_input.py: lat/lon
through the frame's tangent plane, the covariance in the accuracy fields) at its own rate.

HEARTBEAT goes out at the configured rate (MAV_TYPE_ONBOARD_CONTROLLER, autopilot INVALID,
state ACTIVE, or CRITICAL while the estimate is degraded); STATUSTEXT on every health change.
What comes back from the autopilot's side is read by runtime/autopilot_session.py (TIMESYNC
answered, the origin it reports), which also sends the frame origin in modes odometry and
vision.
"""

from __future__ import annotations

import asyncio
import math
import socket
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from cslam_hil.config import MavlinkOutputConfig
from cslam_hil.config.link_values import parse_mavlink_url
from cslam_hil.messages import EstimateOut
from cslam_hil.runtime.autopilot_session import AutopilotSession
from cslam_hil.runtime.geodesy import LocalTangentPlane
from cslam_hil.runtime.gps_input import gps_input_fields, velocity_north_east
from cslam_hil.supervision import Supervisor

__all__ = ["MavlinkOutput", "enu_to_ned_covariance6"]

Z_VARIANCE_M2 = 1.0
TILT_VARIANCE_RAD2 = 0.01
_MAV_FRAME_LOCAL_FRD = 20
_MAV_FRAME_BODY_FRD = 12
_MAV_ESTIMATOR_TYPE_LIDAR = 7
_MAV_TYPE_ONBOARD_CONTROLLER = 18
_MAV_AUTOPILOT_INVALID = 8
_MAV_STATE_ACTIVE = 4
_MAV_STATE_CRITICAL = 5


_ODOMETRY = mavlink2.MAVLink_odometry_message
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_CRC16 = struct.Struct("<H")


def enu_to_ned_covariance6(cov3: tuple[float, ...]) -> list[float]:
    """Upper triangle (21) of the NED (x, y, z, roll, pitch, yaw) covariance from the ENU
    (x, y, psi) 3x3 one: x/y swap, yaw changes sign."""
    # ENU (e=0, n=1, psi=2) -> NED 6-vector (x=n, y=e, yaw=-psi): the entries pairing yaw
    # with a position change sign (as -1.0 * c), yaw-yaw keeps it; z, roll and pitch are
    # uncorrelated with fixed variances. Row by row: x (6), y (5), z (4), roll (3),
    # pitch (2), yaw (1).
    c = cov3
    z, t = Z_VARIANCE_M2, TILT_VARIANCE_RAD2
    return [
        c[4], c[3], 0.0, 0.0, 0.0, -1.0 * c[5],
        c[0], 0.0, 0.0, 0.0, -1.0 * c[2],
        z, 0.0, 0.0, 0.0,
        t, 0.0, 0.0,
        t, 0.0,
        c[8],
    ]  # fmt: skip


class MavlinkOutput:
    """Sends to ``udpout:HOST:PORT`` or a serial device; never raises on a send failure
    (the link to the autopilot may come and go), counts it instead.

    ``frame_origin``: the frame's tangent plane once known (the estimator's, configured or
    from the first fix), for the origin messages and GPS_INPUT's latitude and longitude;
    ``monotonic_ns``: the runtime clock, for TIMESYNC answers (None: answered with the time
    of the last tick). :meth:`attach` starts reading what the autopilot side sends."""

    def __init__(
        self,
        cfg: MavlinkOutputConfig,
        system_id: int,
        frame_origin: Callable[[], LocalTangentPlane | None] | None = None,
        monotonic_ns: Callable[[], int] | None = None,
    ) -> None:
        self.cfg = cfg
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=cfg.component_id)
        self._sock: socket.socket | None = None
        self._addr: tuple[str, int] | None = None
        self._serial: Any = None
        target = parse_mavlink_url(cfg.url)
        if isinstance(target, tuple):
            self._addr = target
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setblocking(False)
        else:
            import serial  # pyserial

            self._serial = serial.Serial(target, cfg.baudrate, timeout=0, write_timeout=0)
        self._hb_period_ns = int(1e9 / cfg.heartbeat_hz)
        self._next_hb_ns: int | None = None
        self._reset_counter = 0
        self.sent = 0
        self.send_errors = 0
        # Frames built here rather than by pymavlink's message objects (same bytes) where
        # pymavlink would build them plainly: MAVLink 2 and (checked per frame) no signing.
        self.lean = mavlink2.WIRE_PROTOCOL_VERSION == "2.0"
        self._frame_origin = frame_origin or (lambda: None)
        self._monotonic_ns = monotonic_ns
        self._last_tick_ns = 0
        self.session = AutopilotSession(
            cfg.origin,
            self.mav,
            self._send,
            self._frame_origin,
            announce_origin=cfg.mode != "gps_input",
        )
        self._gps_period_ns = int(1e9 / cfg.gps_input.rate_hz)
        self._next_gps_ns: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.read_errors = 0

    # --- what comes back -----------------------------------------------------------------

    def attach(self, loop: asyncio.AbstractEventLoop, supervisor: Supervisor | None = None) -> None:
        """Read the autopilot side's bytes in ``loop`` (a reader callback, no task): TIMESYNC
        requests are answered as they arrive. With ``supervisor``, an exception in handling
        them is reported as "autopilot-receive" (cslam_hil/supervision.py), not lost."""
        fd = self._sock.fileno() if self._sock is not None else self._serial.fileno()
        if supervisor is None:
            loop.add_reader(fd, self._readable)
        else:
            loop.add_reader(fd, supervisor.call, "autopilot-receive", self._readable)
        self._loop = loop

    def _readable(self) -> None:
        now = self._monotonic_ns() if self._monotonic_ns is not None else self._last_tick_ns
        try:
            while True:
                if self._sock is not None:
                    data = self._sock.recv(65536)
                else:
                    data = self._serial.read(self._serial.in_waiting or 1)
                if not data:
                    return
                self.session.on_bytes(data, now)
        except BlockingIOError:
            return
        except OSError:
            # ICMP port unreachable while nobody listens yet, a serial hiccup: not fatal.
            self.read_errors += 1

    def _frame_v2(self, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
        """A MAVLink 2 frame as pymavlink's ``pack`` builds it (unsigned): trailing zero
        bytes of the payload dropped (one kept), header, payload, CRC-16/MCRF4XX over
        header (less the magic byte) and payload, then the message's CRC extra."""
        mav = self.mav
        body = payload.rstrip(b"\x00") or payload[:1]
        frame = (
            _V2_HEADER.pack(
                253,
                len(body),
                0,
                0,
                mav.seq,
                mav.srcSystem,
                mav.srcComponent,
                msg_id & 0xFFFF,
                msg_id >> 16,
            )
            + body
        )
        crc = mavlink2.x25crc(frame[1:])
        crc.accumulate(bytes((crc_extra,)))
        return frame + _CRC16.pack(crc.crc)

    def _send(self, msg: Any) -> None:
        self._write(msg.pack(self.mav))

    def _write(self, buf: bytes) -> None:
        # Every frame takes the next sequence number (as MAVLink.send does), lost or not:
        # the autopilot counts gaps in it as link loss.
        self.mav.seq = (self.mav.seq + 1) % 256
        try:
            if self._sock is not None and self._addr is not None:
                self._sock.sendto(buf, self._addr)
            elif self._serial is not None:
                self._serial.write(buf)
            self.sent += 1
        except OSError:
            self.send_errors += 1

    def publish(self, est: EstimateOut) -> None:
        if self.cfg.mode == "gps_input":
            self._publish_gps_input(est)
            return
        e, n, psi = est.pose
        yaw_ned = math.remainder(math.pi / 2 - psi, 2 * math.pi)
        t_us = est.time_ns // 1000
        cov = enu_to_ned_covariance6(est.covariance)
        u, v = est.velocity_body_mps
        if self.cfg.mode == "odometry":
            q = [math.cos(yaw_ned / 2), 0.0, 0.0, math.sin(yaw_ned / 2)]
            vel_cov = [math.nan] + [0.0] * 20
            if self.lean and not self.mav.signing.sign_outgoing:
                # The payload in ODOMETRY's own field order (pymavlink's struct), framed
                # by _frame_v2: the bytes odometry_encode(...).pack() gives, without the
                # message object (a tenth of the publication's cost).
                payload = _ODOMETRY.unpacker.pack(
                    t_us,
                    n,
                    e,
                    0.0,
                    *q,
                    u,
                    -v,
                    0.0,
                    0.0,
                    0.0,
                    -est.yaw_rate_radps,
                    *cov,
                    *vel_cov,
                    _MAV_FRAME_LOCAL_FRD,
                    _MAV_FRAME_BODY_FRD,
                    self._reset_counter,
                    _MAV_ESTIMATOR_TYPE_LIDAR,
                    0 if est.degraded else 100,
                )
                self._write(self._frame_v2(_ODOMETRY.id, _ODOMETRY.crc_extra, payload))
                return
            self._send(
                self.mav.odometry_encode(
                    t_us,
                    _MAV_FRAME_LOCAL_FRD,
                    _MAV_FRAME_BODY_FRD,
                    n,
                    e,
                    0.0,
                    q,
                    u,
                    -v,
                    0.0,
                    0.0,
                    0.0,
                    -est.yaw_rate_radps,
                    cov,
                    vel_cov,
                    self._reset_counter,
                    _MAV_ESTIMATOR_TYPE_LIDAR,
                    0 if est.degraded else 100,
                )
            )
        else:
            self._send(
                self.mav.vision_position_estimate_encode(t_us, n, e, 0.0, 0.0, 0.0, yaw_ned, cov)
            )
            vn, ve = velocity_north_east(est)
            self._send(self.mav.vision_speed_estimate_encode(t_us, vn, ve, 0.0))

    def _publish_gps_input(self, est: EstimateOut) -> None:
        # At gps_input.rate_hz on the measurement clock (5 % early still counts: the
        # publications come at the pose rate with jitter), once the plane is known.
        due = self._next_gps_ns
        if due is not None and est.time_ns < due - self._gps_period_ns // 20:
            return
        plane = self._frame_origin()
        if plane is None:
            return
        self._next_gps_ns = (due if due is not None else est.time_ns) + self._gps_period_ns
        if self._next_gps_ns <= est.time_ns:  # after a gap, not a burst to catch up
            self._next_gps_ns = est.time_ns + self._gps_period_ns
        f = gps_input_fields(
            est, plane, self.cfg.gps_input, self.cfg.origin.altitude_m, Z_VARIANCE_M2
        )
        self._send(self.mav.gps_input_encode(*f.encode_args()))

    def status(self, severity: int, text: str, host_mono_ns: int) -> None:
        self._send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def tick(self, host_mono_ns: int, degraded: bool) -> None:
        self._last_tick_ns = host_mono_ns
        self.session.tick(host_mono_ns)
        if self._next_hb_ns is not None and host_mono_ns < self._next_hb_ns:
            return
        self._next_hb_ns = host_mono_ns + self._hb_period_ns
        self._send(
            self.mav.heartbeat_encode(
                _MAV_TYPE_ONBOARD_CONTROLLER,
                _MAV_AUTOPILOT_INVALID,
                0,
                0,
                _MAV_STATE_CRITICAL if degraded else _MAV_STATE_ACTIVE,
            )
        )

    def close(self) -> None:
        if self._loop is not None and not self._loop.is_closed():
            fd = self._sock.fileno() if self._sock is not None else self._serial.fileno()
            self._loop.remove_reader(fd)
            self._loop = None
        if self._sock is not None:
            self._sock.close()
        if self._serial is not None:
            self._serial.close()
