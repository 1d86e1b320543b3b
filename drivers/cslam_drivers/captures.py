"""Raw device bytes out of capture files, for emulators and tests.

Capture formats are file formats, not device streams: these helpers return what the device
sent, in order, with the capture's time stamps, so an emulator can replay exactly those
bytes (UDP datagrams, TCP payloads) and a decoder can read them.

:func:`load_capture` gives a capture file of any format as a
:class:`~cslam_drivers.transport.Capture`, what ``decode`` parses and ``emulate`` replays:

- ``tlog``: one chunk per record at its logged host time (:mod:`cslam_drivers.mavlink.tlog`).
- ``velodyne`` (and any format given a ``.pcap``): the UDP payloads of a libpcap file, one
  datagram per chunk at its capture time; ``udp_port`` keeps only one destination port.
- ``cola-a``/``cola-b`` given a ``.json``: SICK's pcap_json_converter output; the telegrams
  the scanner sent (answers and scan events, not the host's requests) at their
  ``tcp.time_relative``.
- ``kvh`` given the text log of the shared 1750 recording (a test script's decoded
  output, not the unit's bytes): each line re-encoded as the frame the unit sent in
  delta-angle, radian mode, one frame per millisecond (the configured 1000 Hz).
- anything else: the file's bytes, untimed: cut after each line for line protocols, every
  ``chunk_size`` bytes for binary ones, timed as an 8N1 serial line at ``baud`` delivers them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

from cslam_drivers.laser.sick import sick_capture_payloads
from cslam_drivers.mavlink.tlog import read_tlog_capture
from cslam_drivers.transport.capture import Capture

__all__ = [
    "CaptureOptions",
    "UdpDatagram",
    "load_capture",
    "pcap_udp_payloads",
    "sick_capture_payloads",
]

_PCAP_MAGIC = {
    b"\xd4\xc3\xb2\xa1": ("<", 1e-6),
    b"\xa1\xb2\xc3\xd4": (">", 1e-6),
    b"\x4d\x3c\xb2\xa1": ("<", 1e-9),
    b"\xa1\xb2\x3c\x4d": (">", 1e-9),
}
_LINKTYPE_ETHERNET = 1
_LINKTYPE_RAW = 101


@dataclass(frozen=True, slots=True)
class UdpDatagram:
    """One UDP datagram of a capture: capture time (Unix ns), ports, payload."""

    time_ns: int
    src_port: int
    dst_port: int
    payload: bytes


def pcap_udp_payloads(path: str | Path, dst_port: int | None = None) -> list[UdpDatagram]:
    """UDP datagrams over IPv4 in a classic libpcap file (Ethernet, optionally 802.1Q, or raw
    IP link type), optionally only those to ``dst_port``. Raises ValueError on a file that is
    not a pcap; a truncated last record is dropped."""
    data = Path(path).read_bytes()
    if len(data) < 24 or data[:4] not in _PCAP_MAGIC:
        raise ValueError(f"{path}: not a libpcap file")
    endian, tick = _PCAP_MAGIC[data[:4]]
    linktype = struct.unpack_from(endian + "I", data, 20)[0]
    if linktype not in (_LINKTYPE_ETHERNET, _LINKTYPE_RAW):
        raise ValueError(f"{path}: unsupported link type {linktype}")
    rec = struct.Struct(endian + "IIII")
    out: list[UdpDatagram] = []
    pos = 24
    while pos + 16 <= len(data):
        sec, frac, incl, _ = rec.unpack_from(data, pos)
        pos += 16
        pkt = data[pos : pos + incl]
        pos += incl
        if len(pkt) < incl:
            break
        ip = 0
        if linktype == _LINKTYPE_ETHERNET:
            if len(pkt) < 14:
                continue
            ethertype = int.from_bytes(pkt[12:14], "big")
            ip = 14
            if ethertype == 0x8100:  # 802.1Q VLAN tag
                ethertype = int.from_bytes(pkt[16:18], "big")
                ip = 18
            if ethertype != 0x0800:
                continue
        if len(pkt) < ip + 20 or pkt[ip] >> 4 != 4 or pkt[ip + 9] != 17:
            continue  # not IPv4, or not UDP
        ihl = (pkt[ip] & 0x0F) * 4
        udp = ip + ihl
        if len(pkt) < udp + 8:
            continue
        sport, dport, length = struct.unpack_from(">HHH", pkt, udp)
        if dst_port is not None and dport != dst_port:
            continue
        payload = pkt[udp + 8 : udp + max(length, 8)]
        t_ns = sec * 1_000_000_000 + round(frac * tick * 1e9)
        out.append(UdpDatagram(t_ns, sport, dport, payload))
    return out


# Where untimed logs of text protocols are cut: after each line (or CoLa-A telegram's ETX),
# as a device writes them.
SPLIT_AFTER: dict[str, bytes] = {
    "nmea": b"\n",
    "gpsd_json": b"\n",
    "pd6": b"\n",
    "waterlinked": b"\n",
    "cola-a": b"\x03",
}


@dataclass(frozen=True, slots=True)
class CaptureOptions:
    """How an untimed file is cut and timed, and which packets a pcap contributes."""

    baud: int = 115200  # line rate that times an untimed stream (10 bits per byte)
    chunk_size: int = 256  # bytes per chunk of an untimed binary stream
    udp_port: int | None = None  # pcap: keep only datagrams to this port (None: all)

    def validate(self) -> None:
        if self.baud <= 0:
            raise ValueError(f"baud must be > 0, got {self.baud}")
        if self.chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0, got {self.chunk_size}")
        if self.udp_port is not None and not 0 < self.udp_port < 65536:
            raise ValueError(f"udp_port must be in 1..65535, got {self.udp_port}")


def _kvh_text_log_frames(text: str) -> list[bytes] | None:
    """Frames for the KVH test script's text lines, or None when ``text`` is not such a log.

    Line: const, counter, sample, status ('0b1110111' or 'unknown'), 'delta (rad):' x y z,
    'angle (deg):' x y z. The deltas are degrees whatever the label says (they sum to the
    angle column).
    """
    from cslam_drivers.fog.protocol import encode_kvh

    frames = []
    for line in text.splitlines():
        p = line.split()
        if len(p) < 9 or p[4:6] != ["delta", "(rad):"]:
            return None
        status = 0x77 if p[3] == "unknown" else int(p[3], 2)
        delta_rad = (
            math.radians(float(p[6])),
            math.radians(float(p[7])),
            math.radians(float(p[8])),
        )
        frames.append(encode_kvh(delta_rad, (0.0, 0.0, 1.0), status, int(p[1]) % 128, 30))
    return frames or None


def load_capture(fmt: str, path: str | Path, options: CaptureOptions | None = None) -> Capture:
    """The capture in ``path`` as format ``fmt`` records or streams it."""
    o = options or CaptureOptions()
    o.validate()
    p = Path(path)
    suffix = p.suffix.lower()
    if fmt == "tlog":
        return read_tlog_capture(p)
    if fmt == "velodyne" or suffix in (".pcap", ".cap"):
        port = o.udp_port if o.udp_port is not None else (2368 if fmt == "velodyne" else None)
        datagrams = pcap_udp_payloads(p, port)
        return Capture.from_timed(
            ((d.time_ns, d.payload) for d in datagrams), datagrams=True, utc=True
        )
    if fmt in ("cola-a", "cola-b") and suffix == ".json":
        telegrams = sick_capture_payloads(p)
        return Capture.from_timed(
            (round(t * 1e9), b) for t, b in sorted(telegrams, key=lambda x: x[0])
        )
    data = p.read_bytes()
    if fmt == "kvh" and data[:1] in (b" ", b"1"):
        try:
            frames = _kvh_text_log_frames(data.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            frames = None
        if frames is not None:
            return Capture.from_timed(
                ((i * 1_000_000, f) for i, f in enumerate(frames)), datagrams=False
            )
    split = SPLIT_AFTER.get(fmt)
    return Capture.from_bytes(data, chunk_size=o.chunk_size, baud=o.baud, split_after=split)
