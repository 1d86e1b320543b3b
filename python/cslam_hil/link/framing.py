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
is newer than the last accepted one of its (link id, system, component) stream, not more
than :data:`MAX_AHEAD_S` ahead of our time (one well-signed frame from a sender whose clock
jumped years ahead would otherwise make all its later frames look replayed), and a new
stream is at most one minute behind our time. With a key set, unsigned frames are rejected
(and counted); without one, signatures are not checked.

The last timestamps survive a restart through :meth:`TunnelFraming.signing_state` and
:meth:`TunnelFraming.restore_signing_state` (the file is written by the I/O layer,
:mod:`cslam_hil.link.signing_state`): :attr:`TunnelFraming.state_due` turns true as soon as
any stream runs more than :data:`STATE_SLACK_S` past what was last handed out, so a
restarted endpoint that starts every known stream at its saved value plus that slack
rejects every frame it had accepted before (a capture replayed after a restart). Our own
outgoing timestamp is kept the same way, so that a restart on a clock that went back does
not make our peers take our new frames for replays.

Datagram transports hand over one datagram at a time (:meth:`TunnelFraming.unpack`), each
parsed on its own: a corrupt length byte cannot swallow the next datagram. A datagram's
frames are checked on the raw bytes first (prefix, length, signature, timestamps), so a
flood of garbage or of forged frames costs a few microseconds a datagram and never reaches
pymavlink's parser; what is not a MAVLink 2 frame is counted as ``corrupt``, apart from
well-formed unsigned frames (``unsigned_rejected``).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from cslam_hil.config.link_values import read_key_file

__all__ = [
    "DEFAULT_PAYLOAD_TYPE",
    "MAX_AHEAD_S",
    "STATE_SLACK_S",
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
MAX_AHEAD_S = 60
"""A frame signed more than this far ahead of our UTC time is rejected (``future``)."""
_MAX_AHEAD = MAX_AHEAD_S * 100_000
STATE_SLACK_S = 1
"""How far a stream may run past its saved timestamp before the state is due again."""
_STATE_SLACK = STATE_SLACK_S * 100_000
_STX2 = 0xFD
_HEADER_LEN = 10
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
    """Bytes that are not a valid MAVLink 2 frame (prefix, length, CRC, or a message id
    the dialect does not know, whose CRC cannot be checked): line noise, garbage."""
    unsigned_rejected: int = 0
    """Unsigned frames while a key is set."""
    bad_signature: int = 0
    """Signed frames whose signature does not match our key."""
    replayed: int = 0
    """Well-signed frames with a timestamp not newer than their stream's last one (or,
    from a sender not heard before, more than a minute behind our time)."""
    future: int = 0
    """Well-signed frames stamped more than MAX_AHEAD_S ahead of our time."""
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
        self._saved: dict[tuple[int, int, int], int] = {}
        self._saved_tx = -1
        self._decoder = mavlink2.MAVLink(None)  # decode() of one whole frame: no state
        self._stream_parser = mavlink2.MAVLink(None)
        self._stream_parser.robust_parsing = True

    # --- signing state across restarts ------------------------------------------------------

    @property
    def state_due(self) -> bool:
        """Whether a stream (or our own timestamp) ran more than :data:`STATE_SLACK_S` past
        the last :meth:`signing_state`: save it now to keep the restart guarantee."""
        if self.key is None:
            return False
        if self._mav.signing.timestamp > self._saved_tx + _STATE_SLACK:
            return True
        saved = self._saved
        return any(
            stamp > saved.get(stream, -_STATE_SLACK - 1) + _STATE_SLACK
            for stream, stamp in self._streams.items()
        )

    def signing_state(self) -> dict[str, object]:
        """The timestamps to keep across a restart (JSON-able); call
        :meth:`state_saved` with it once it is safely stored."""
        return {
            "version": 1,
            "tx": self._mav.signing.timestamp,
            "streams": [[*k, v] for k, v in sorted(self._streams.items())],
        }

    def state_saved(self, state: dict[str, object]) -> None:
        """``state`` (from :meth:`signing_state`) is stored: :attr:`state_due` counts from it."""
        rows = state["streams"]
        assert isinstance(rows, list)
        self._saved = {(a, b, c): stamp for a, b, c, stamp in rows}
        tx = state["tx"]
        assert isinstance(tx, int)
        self._saved_tx = tx

    def restore_signing_state(self, state: dict[str, object]) -> None:
        """Start from a saved :meth:`signing_state`: every saved stream accepts only frames
        stamped after its saved value plus the slack, our own frames go out stamped after
        ours. :class:`ValueError` for a state that is not one."""
        try:
            if state.get("version") != 1:
                raise ValueError(f"signing state version {state.get('version')!r}, expected 1")
            tx = state["tx"]
            rows = state["streams"]
            if not isinstance(tx, int) or not isinstance(rows, list):
                raise TypeError
            streams = {}
            for row in rows:
                link_id, system, component, stamp = row
                if not all(isinstance(v, int) and v >= 0 for v in row):
                    raise TypeError
                streams[(link_id, system, component)] = stamp + _STATE_SLACK
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not a signing state: {exc or 'bad field'}") from None
        for stream, floor in streams.items():
            self._streams[stream] = max(self._streams.get(stream, 0), floor)
            self._saved[stream] = floor - _STATE_SLACK
        if self.key is not None:
            mav = self._mav
            mav.signing.timestamp = max(mav.signing.timestamp, tx + _STATE_SLACK + 1)
            self._saved_tx = tx

    # --- packing ----------------------------------------------------------------------------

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
        """The accepted messages in one datagram (parsed on its own; see the module
        docstring for the checks on raw bytes)."""
        c = self.counters
        out: list[Tunnel | Heartbeat] = []
        # First the frame boundaries: a datagram is whole frames end to end, or garbage
        # (random bytes that start like a frame almost never tile a datagram exactly).
        bounds: list[tuple[int, int, int]] = []
        offset, n = 0, len(data)
        while offset < n:
            if data[offset] != _STX2 or n - offset < _HEADER_LEN + 2:
                break
            signed = data[offset + 2] & mavlink2.MAVLINK_IFLAG_SIGNED
            end = offset + _HEADER_LEN + data[offset + 1] + 2 + (_SIGNATURE_LEN if signed else 0)
            if end > n:
                break
            bounds.append((offset, end, signed))
            offset = end
        if offset != n or not bounds:
            c.corrupt += 1
            return out
        for offset, end, signed in bounds:
            frame = data[offset:end]
            checked = None
            if self.key is not None:
                if not signed:
                    c.unsigned_rejected += 1
                    continue
                checked = self._check_signature(frame, utc_ns)
                if checked is None:
                    continue
            try:
                m = self._decoder.decode(bytearray(frame))
            except (mavlink2.MAVError, struct.error, IndexError, ValueError):
                c.corrupt += 1
                continue
            if isinstance(m, mavlink2.MAVLink_unknown):
                c.corrupt += 1
                continue
            if checked is not None:
                self._commit(checked)
            out += self._sort([m])
        return out

    def unpack_stream(self, data: bytes, utc_ns: int) -> list[Tunnel | Heartbeat]:
        """The accepted messages completed by ``data`` on a byte stream (serial)."""
        c = self.counters
        accepted: list[mavlink2.MAVLink_message] = []
        for m in self._stream_parser.parse_buffer(data) or []:
            if isinstance(m, (mavlink2.MAVLink_bad_data, mavlink2.MAVLink_unknown)):
                c.corrupt += 1
                continue
            if self.key is not None:
                buf = bytes(m.get_msgbuf())
                if not m.get_header().incompat_flags & mavlink2.MAVLINK_IFLAG_SIGNED:
                    c.unsigned_rejected += 1
                    continue
                stream = self._check_signature(buf, utc_ns)
                if stream is None:
                    continue
                self._commit(stream)
            accepted.append(m)
        return self._sort(accepted)

    def _sort(self, messages: list[mavlink2.MAVLink_message]) -> list[Tunnel | Heartbeat]:
        c = self.counters
        out: list[Tunnel | Heartbeat] = []
        for m in messages:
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

    def _check_signature(
        self, frame: bytes, utc_ns: int
    ) -> tuple[tuple[int, int, int], int] | None:
        """``(stream, timestamp)`` of a signed frame whose signature and timestamp are
        good, None (counted) otherwise; the stream is not advanced (see :meth:`_commit`)."""
        assert self.key is not None
        c = self.counters
        digest = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if digest != frame[-6:]:
            c.bad_signature += 1
            return None
        link_id = frame[-_SIGNATURE_LEN]
        lo, hi = _TS.unpack(frame[-12:-6])
        stamp = lo | hi << 32
        stream = (link_id, frame[5], frame[6])
        now = signing_timestamp(utc_ns)
        last = self._streams.get(stream)
        if stamp > now + _MAX_AHEAD:
            c.future += 1
            return None
        if (last is not None and stamp <= last) or (
            last is None and stamp + _NEW_STREAM_WINDOW < now
        ):
            c.replayed += 1
            return None
        return stream, stamp

    def _commit(self, checked: tuple[tuple[int, int, int], int]) -> None:
        stream, stamp = checked
        self._streams[stream] = stamp
