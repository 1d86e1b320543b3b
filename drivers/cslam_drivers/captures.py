"""Capture files of each format loaded as :class:`Capture`: what ``decode`` parses and
``emulate`` replays.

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

import json
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

from cslam_drivers.mavlink.tlog import read_tlog_capture
from cslam_drivers.transport.capture import Capture

__all__ = ["CaptureOptions", "PcapStats", "load_capture", "read_pcap_udp", "read_sick_json"]

LINE_FORMATS = frozenset({"nmea", "pd6", "waterlinked", "cola-a"})

# Commands a SOPAS host sends; everything else in a session came from the scanner.
_SOPAS_HOST_COMMANDS = (b"sRN", b"sWN", b"sMN", b"sEN", b"sRI", b"sWI", b"sMI", b"sEI")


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


@dataclass(slots=True)
class PcapStats:
    packets: int = 0
    udp: int = 0
    skipped: int = 0  # not IPv4/UDP, fragments, other ports, truncated
    ports: dict[int, int] = field(default_factory=dict)  # UDP destination port -> datagrams


_PCAP_MAGIC = {
    b"\xd4\xc3\xb2\xa1": ("<", 1000),  # little-endian, microseconds
    b"\xa1\xb2\xc3\xd4": (">", 1000),
    b"\x4d\x3c\xb2\xa1": ("<", 1),  # nanoseconds
    b"\xa1\xb2\x3c\x4d": (">", 1),
}


def _udp_payload(frame: bytes, linktype: int) -> tuple[int, bytes] | None:
    """(destination port, payload) of an IPv4 UDP packet in a link-layer frame."""
    if linktype == 1:  # Ethernet, possibly VLAN-tagged
        off = 12
        ethertype = struct.unpack_from(">H", frame, off)[0] if len(frame) >= 14 else 0
        while ethertype in (0x8100, 0x88A8) and len(frame) >= off + 6:
            off += 4
            ethertype = struct.unpack_from(">H", frame, off)[0]
        off += 2
    elif linktype == 113:  # Linux cooked capture
        if len(frame) < 16:
            return None
        ethertype = struct.unpack_from(">H", frame, 14)[0]
        off = 16
    elif linktype in (101, 228):  # raw IPv4
        ethertype, off = 0x0800, 0
    else:
        return None
    if ethertype != 0x0800 or len(frame) < off + 20:
        return None
    ihl = (frame[off] & 0x0F) * 4
    total = struct.unpack_from(">H", frame, off + 2)[0]
    flags_fragment = struct.unpack_from(">H", frame, off + 6)[0]
    if frame[off + 9] != 17 or flags_fragment & 0x3FFF:  # not UDP, or a fragment
        return None
    udp = off + ihl
    if len(frame) < udp + 8:
        return None
    dport, length = struct.unpack_from(">HH", frame, udp + 2)
    end = min(off + total, udp + length, len(frame))
    return dport, frame[udp + 8 : end]


def read_pcap_udp(
    path: str | Path, udp_port: int | None = None, stats: PcapStats | None = None
) -> Capture:
    """The UDP payloads of a classic libpcap file, each a datagram at its capture time."""
    data = Path(path).read_bytes()
    st = stats if stats is not None else PcapStats()
    if len(data) < 24 or data[:4] not in _PCAP_MAGIC:
        raise ValueError(f"{path}: not a libpcap file (pcapng is not supported)")
    order, ns_per_unit = _PCAP_MAGIC[data[:4]]
    linktype = struct.unpack_from(order + "I", data, 20)[0] & 0x0FFFFFFF
    chunks: list[tuple[int, bytes]] = []
    i = 24
    while i + 16 <= len(data):
        sec, frac, incl, _orig = struct.unpack_from(order + "IIII", data, i)
        frame = data[i + 16 : i + 16 + incl]
        i += 16 + incl
        st.packets += 1
        got = _udp_payload(frame, linktype) if len(frame) == incl else None
        if got is None:
            st.skipped += 1
            continue
        port, payload = got
        st.ports[port] = st.ports.get(port, 0) + 1
        if udp_port is not None and port != udp_port:
            st.skipped += 1
            continue
        st.udp += 1
        chunks.append((sec * 1_000_000_000 + frac * ns_per_unit, payload))
    return Capture.from_timed(chunks, datagrams=True, utc=True)


def _sopas_command(telegram: bytes) -> bytes:
    if telegram.startswith(b"\x02\x02\x02\x02"):  # CoLa-B: STX x4, length, command
        return telegram[8:11]
    return telegram.lstrip(b"\x02")[:3]  # CoLa-A: STX, command


def read_sick_json(path: str | Path, include_host: bool = False) -> Capture:
    """Telegrams of a SICK pcap_json_converter file, at their ``tcp.time_relative``."""
    entries = json.loads(Path(path).read_text())
    chunks: list[tuple[int, bytes]] = []
    for entry in entries:
        tcp = entry["_source"]["layers"]["tcp"]
        payload = bytes.fromhex(tcp["tcp.payload"].replace(":", ""))
        if not include_host and _sopas_command(payload) in _SOPAS_HOST_COMMANDS:
            continue
        t_ns = round(float(tcp["Timestamps"]["tcp.time_relative"]) * 1e9)
        chunks.append((t_ns, payload))
    chunks.sort(key=lambda c: c[0])
    return Capture.from_timed(chunks)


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
        return read_pcap_udp(p, port)
    if fmt in ("cola-a", "cola-b") and suffix == ".json":
        return read_sick_json(p)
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
    split = b"\n" if fmt in LINE_FORMATS else None
    return Capture.from_bytes(data, chunk_size=o.chunk_size, baud=o.baud, split_after=split)
