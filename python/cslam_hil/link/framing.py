"""Link payloads in MAVLink 2 TUNNEL frames (common.xml, id 385), signed; sans-I/O.

Frames are built and parsed by pymavlink's MAVLink 2 ``common`` dialect (every stock router
forwards TUNNEL: it has target fields and a known CRC extra). Our payloads travel with a
private ``payload_type`` (>= 32768, MAV_TUNNEL_PAYLOAD_TYPE reserves the lower half) and
their length in ``payload_length``. HEARTBEATs (MAV_TYPE_ONBOARD_CONTROLLER) announce a
system to routers and to the fusion node, which learns where each boat is from them.

Signing (MAVLink 2, a 32-byte secret): outgoing frames are signed by pymavlink with the
timestamp set from the caller's UTC time (10 us units since 2015-01-01, never going back);
incoming frames are checked here rather than by pymavlink, which records a stream's
timestamp before comparing the signature (one forged frame with a future timestamp would
lock the real sender out). A frame is accepted when its signature matches, its timestamp
is newer than the last accepted one of its (link id, system, component) stream, and a new
stream is at most one minute behind our time. With a key set, unsigned frames are rejected
(and counted); without one, signatures are not checked.

Datagram transports hand over one datagram at a time (:meth:`TunnelFraming.unpack`), each
parsed on its own: a corrupt length byte cannot swallow the next datagram.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from cslam_hil.config.link_values import read_key_file

__all__ = [
    "DEFAULT_PAYLOAD_TYPE",
    "FramingCounters",
    "Heartbeat",
    "Tunnel",
    "TunnelFraming",
    "read_key_file",
    "signing_timestamp",
]

DEFAULT_PAYLOAD_TYPE = 0xC51A  # private range (>= 32768): "cslam"
_SIGNING_EPOCH_S = 1_420_070_400  # 2015-01-01T00:00:00Z
_NEW_STREAM_WINDOW = 60 * 100_000  # one minute in 10 us units
_MAV_TYPE_ONBOARD_CONTROLLER = 18
_MAV_AUTOPILOT_INVALID = 8
_MAV_STATE_ACTIVE = 4
_SIGNATURE_LEN = 13
_TS = struct.Struct("<IH")


def signing_timestamp(utc_ns: int) -> int:
    """MAVLink signing time (10 us since 2015-01-01 UTC) of a UTC time in ns."""
    return max(0, (utc_ns - _SIGNING_EPOCH_S * 1_000_000_000) // 10_000)


@dataclass(frozen=True, slots=True)
class Tunnel:
    """One accepted TUNNEL payload."""

    source_system: int
    source_component: int
    target_system: int
    payload: bytes


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """A HEARTBEAT from a system on the link."""

    source_system: int
    source_component: int


@dataclass
class FramingCounters:
    """Every received frame ends in exactly one of these."""

    frames_sent: int = 0
    tunnels_received: int = 0
    """Accepted TUNNEL frames with our payload type, for us or broadcast."""
    heartbeats_received: int = 0
    corrupt: int = 0
    """Bytes that are not a valid MAVLink frame (CRC, length, prefix)."""
    unsigned_rejected: int = 0
    """Unsigned frames while a key is set."""
    bad_signature: int = 0
    """Signed frames whose signature does not match our key."""
    replayed: int = 0
    """Well-signed frames with a timestamp not newer than their stream's last one."""
    not_for_us: int = 0
    """TUNNELs addressed to another system, or with another payload type."""
    other_messages: int = 0
    """Valid frames of messages this link does not use."""


class TunnelFraming:
    """Packs our payloads into TUNNEL frames from ``system_id``/``component_id`` and
    unpacks received bytes into accepted payloads (see the module docstring)."""

    def __init__(
        self,
        system_id: int,
        component_id: int,
        payload_type: int = DEFAULT_PAYLOAD_TYPE,
        key: bytes | None = None,
        link_id: int = 0,
    ) -> None:
        if not 1 <= system_id <= 255 or not 0 <= component_id <= 255:
            raise ValueError("system_id must be in 1..255 and component_id in 0..255")
        if not 32768 <= payload_type <= 65535:
            raise ValueError(
                f"payload_type must be a private type in 32768..65535, got {payload_type}"
            )
        if key is not None and len(key) != 32:
            raise ValueError(f"the signing key must be 32 bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError("link_id must be in 0..255")
        self.system_id = system_id
        self.payload_type = payload_type
        self.key = key
        self.counters = FramingCounters()
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        if key is not None:
            self._mav.signing.secret_key = key
            self._mav.signing.link_id = link_id
            self._mav.signing.sign_outgoing = True
        self._streams: dict[tuple[int, int, int], int] = {}
        self._stream_parser = mavlink2.MAVLink(None)
        self._stream_parser.robust_parsing = True

    def _pack(self, msg: mavlink2.MAVLink_message, utc_ns: int) -> bytes:
        mav = self._mav
        if self.key is not None:
            mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp(utc_ns))
        frame = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        self.counters.frames_sent += 1
        return frame

    def pack(self, target_system: int, payload: bytes, utc_ns: int) -> bytes:
        """A TUNNEL frame carrying ``payload`` (at most 128 bytes) to ``target_system``."""
        n = len(payload)
        if n > 128:
            raise ValueError(f"a TUNNEL payload holds at most 128 bytes, got {n}")
        msg = self._mav.tunnel_encode(
            target_system, 0, self.payload_type, n, list(payload.ljust(128, b"\x00"))
        )
        return self._pack(msg, utc_ns)

    def heartbeat(self, utc_ns: int) -> bytes:
        msg = self._mav.heartbeat_encode(
            _MAV_TYPE_ONBOARD_CONTROLLER, _MAV_AUTOPILOT_INVALID, 0, 0, _MAV_STATE_ACTIVE
        )
        return self._pack(msg, utc_ns)

    def unpack(self, data: bytes, utc_ns: int) -> list[Tunnel | Heartbeat]:
        """The accepted messages in one datagram (parsed on its own)."""
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        out = self._accept(parser.parse_buffer(data) or [], utc_ns)
        if parser.buf_len():
            self.counters.corrupt += 1  # a truncated frame (or a bad length) at the end
        return out

    def unpack_stream(self, data: bytes, utc_ns: int) -> list[Tunnel | Heartbeat]:
        """The accepted messages completed by ``data`` on a byte stream (serial)."""
        return self._accept(self._stream_parser.parse_buffer(data) or [], utc_ns)

    def _accept(
        self, messages: list[mavlink2.MAVLink_message], utc_ns: int
    ) -> list[Tunnel | Heartbeat]:
        c = self.counters
        out: list[Tunnel | Heartbeat] = []
        for m in messages:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                c.corrupt += 1
                continue
            if not self._signature_ok(m, utc_ns):
                continue
            if isinstance(m, mavlink2.MAVLink_heartbeat_message):
                c.heartbeats_received += 1
                out.append(Heartbeat(m.get_srcSystem(), m.get_srcComponent()))
            elif isinstance(m, mavlink2.MAVLink_tunnel_message):
                if m.payload_type != self.payload_type or m.target_system not in (
                    0,
                    self.system_id,
                ):
                    c.not_for_us += 1
                    continue
                if m.payload_length > 128:
                    c.corrupt += 1
                    continue
                payload = bytes(m.payload[: m.payload_length])
                out.append(
                    Tunnel(m.get_srcSystem(), m.get_srcComponent(), m.target_system, payload)
                )
                c.tunnels_received += 1
            else:
                c.other_messages += 1
        return out

    def _signature_ok(self, m: mavlink2.MAVLink_message, utc_ns: int) -> bool:
        if self.key is None:
            return True
        c = self.counters
        buf = bytes(m.get_msgbuf())
        if not m.get_header().incompat_flags & mavlink2.MAVLINK_IFLAG_SIGNED:
            c.unsigned_rejected += 1
            return False
        digest = hashlib.sha256(self.key + buf[:-6]).digest()[:6]
        if digest != buf[-6:]:
            c.bad_signature += 1
            return False
        link_id = buf[-_SIGNATURE_LEN]
        lo, hi = _TS.unpack(buf[-12:-6])
        stamp = lo | hi << 32
        stream = (link_id, m.get_srcSystem(), m.get_srcComponent())
        last = self._streams.get(stream)
        if last is not None and stamp <= last:
            c.replayed += 1
            return False
        if last is None and stamp + _NEW_STREAM_WINDOW < signing_timestamp(utc_ns):
            c.replayed += 1
            return False
        self._streams[stream] = stamp
        return True
