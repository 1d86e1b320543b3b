"""What the companion owes the autopilot besides the estimate: the origin, and TIMESYNC.

- **Origin.** ArduPilot fuses external navigation (ODOMETRY, VISION_*) only once its EKF
  has an origin; without GNSS nothing gives it one. The session sends
  SET_GPS_GLOBAL_ORIGIN (and, when configured, SET_HOME_POSITION) at the boat's frame
  origin, so that the autopilot's local frame and ours are the same plane. ArduPilot takes
  the first and ignores later ones, and reports its origin as GPS_GLOBAL_ORIGIN (its home as
  HOME_POSITION); until that report matches, the message is resent every ``interval_s``,
  afterwards every ``refresh_s`` (an autopilot that rebooted has lost its origin). Units as
  the messages define them: 1e-7 degrees, millimetres above mean sea level.
- **TIMESYNC.** A request (``tc1 == 0``) is answered at once with ``tc1`` = our host
  monotonic clock in nanoseconds, the clock the estimate's ``time_usec`` is on, and the
  request's ``ts1``; answers to others' requests are ignored.

Only the few message ids the session reads are handed to pymavlink's parser: a router
forwards every telemetry frame of the autopilot to us, and parsing them all in Python would
cost the daemon for nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from cslam_hil.config import MavlinkOriginConfig
from cslam_hil.runtime.geodesy import LocalTangentPlane

__all__ = ["AutopilotSession", "SessionStats", "wanted_frames"]

_TIMESYNC = 111
_GPS_GLOBAL_ORIGIN = 49
_HOME_POSITION = 242
_WANTED = frozenset((_TIMESYNC, _GPS_GLOBAL_ORIGIN, _HOME_POSITION))
_MAX_PENDING = 4096  # bytes kept of an unfinished frame (a MAVLink 2 frame is <= 280)


def wanted_frames(buf: bytearray, wanted: frozenset[int] = _WANTED) -> list[bytes]:
    """Cut the complete MAVLink 1/2 frames off the front of ``buf`` (in place) and return
    those whose message id is in ``wanted``; bytes before a start marker are dropped and an
    unfinished frame stays in ``buf``. The CRC is left to the parser."""
    out: list[bytes] = []
    i, n = 0, len(buf)
    while i < n:
        magic = buf[i]
        if magic == 0xFD:
            if n - i < 10:
                break
            size = 12 + buf[i + 1] + (13 if buf[i + 2] & 0x01 else 0)
            msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
        elif magic == 0xFE:
            if n - i < 6:
                break
            size = 8 + buf[i + 1]
            msg_id = buf[i + 5]
        else:
            i += 1
            continue
        if n - i < size:
            break
        if msg_id in wanted:
            out.append(bytes(buf[i : i + size]))
        i += size
    del buf[:i]
    if len(buf) > _MAX_PENDING:
        del buf[:]
    return out


@dataclass(slots=True)
class SessionStats:
    origin_sent: int = 0
    home_sent: int = 0
    origin_confirmed: bool = False
    home_confirmed: bool = False
    timesync_answered: int = 0
    frames_read: int = 0  # frames of interest parsed


class AutopilotSession:
    """See the module docstring. ``send`` writes one pymavlink message; ``mav`` encodes
    them; ``frame_origin`` gives the frame's tangent plane once it is known (configured, or
    the first fix); ``altitude_m`` is the origin's height above mean sea level."""

    def __init__(
        self,
        cfg: MavlinkOriginConfig,
        mav: Any,
        send: Callable[[Any], None],
        frame_origin: Callable[[], LocalTangentPlane | None],
        *,
        announce_origin: bool,
    ) -> None:
        self.cfg = cfg
        self.mav = mav
        self._send = send
        self._frame_origin = frame_origin
        self._announce = announce_origin and cfg.enabled
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self._pending = bytearray()
        self._next_origin_ns: int | None = None
        self._sent_e7: tuple[int, int] | None = None
        self.stats = SessionStats()

    # --- inbound -------------------------------------------------------------------------

    def on_bytes(self, data: bytes, now_mono_ns: int) -> None:
        """Bytes from the autopilot's side (a datagram or a serial read)."""
        self._pending += data
        for frame in wanted_frames(self._pending):
            for msg in self._parser.parse_buffer(frame) or ():
                self.stats.frames_read += 1
                self._handle(msg, now_mono_ns)

    def _handle(self, msg: Any, now_mono_ns: int) -> None:
        kind = msg.get_type()
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request; a non-zero tc1 is someone's answer
                self._send(self.mav.timesync_encode(now_mono_ns, msg.ts1))
                self.stats.timesync_answered += 1
            return
        if msg.get_srcSystem() != self.cfg.target_system or self._sent_e7 is None:
            return
        here = (msg.latitude, msg.longitude)
        if kind == "GPS_GLOBAL_ORIGIN" and here == self._sent_e7:
            self._confirmed("origin")
        elif kind == "HOME_POSITION" and here == self._sent_e7:
            self._confirmed("home")

    def _confirmed(self, what: str) -> None:
        # The next send comes at the period already set; the ones after it at refresh_s.
        if what == "origin":
            self.stats.origin_confirmed = True
        else:
            self.stats.home_confirmed = True

    # --- outbound ------------------------------------------------------------------------

    def tick(self, now_mono_ns: int) -> None:
        """Send the origin (and home) when due."""
        if not self._announce:
            return
        if self._next_origin_ns is not None and now_mono_ns < self._next_origin_ns:
            return
        plane = self._frame_origin()
        if plane is None:
            return  # the first fix has not come yet
        lat, lon = round(plane.lat_deg * 1e7), round(plane.lon_deg * 1e7)
        alt_mm = round(self.cfg.altitude_m * 1000.0)
        if self._sent_e7 != (lat, lon):  # a new origin: confirmations start over
            self.stats.origin_confirmed = self.stats.home_confirmed = False
        self._sent_e7 = (lat, lon)
        t_us = now_mono_ns // 1000
        target = self.cfg.target_system
        self._send(self.mav.set_gps_global_origin_encode(target, lat, lon, alt_mm, t_us))
        self.stats.origin_sent += 1
        if self.cfg.set_home:
            # Home at the origin: local position zero, no surface orientation or approach.
            self._send(
                self.mav.set_home_position_encode(
                    target, lat, lon, alt_mm, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0,
                    0.0, t_us,
                )
            )  # fmt: skip
            self.stats.home_sent += 1
        done = self.stats.origin_confirmed and (self.stats.home_confirmed or not self.cfg.set_home)
        period = self.cfg.refresh_s if done else self.cfg.interval_s
        self._next_origin_ns = now_mono_ns + int(period * 1e9)
