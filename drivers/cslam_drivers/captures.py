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
from cslam_drivers.transport.capture import Capture, SkippedPart, count_skipped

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


_PCAP_MAX_RECORD = 262_144  # libpcap's largest snapshot length
_PCAP_MAX_STEP_S = 86_400  # records of one capture a day apart: one is damaged


class _PcapRecords:
    """The record layout of one pcap file: which 16-byte record headers are believable."""

    def __init__(self, data: bytes, endian: str, tick: float) -> None:
        self.data = data
        self.header = struct.Struct(endian + "IIII")
        self.snaplen = struct.unpack_from(endian + "I", data, 16)[0] or _PCAP_MAX_RECORD
        self.frac_limit = round(1.0 / tick)  # 1e6 for microseconds, 1e9 for nanoseconds

    def plausible(self, pos: int, previous_s: int | None) -> bool:
        """A record header at ``pos`` whose record fits the file (or is its cut last one)."""
        if pos + 16 > len(self.data):
            return False
        sec, frac, incl, orig = self.header.unpack_from(self.data, pos)
        if frac >= self.frac_limit or incl > min(self.snaplen, _PCAP_MAX_RECORD) or incl > orig:
            return False
        return previous_s is None or abs(sec - previous_s) <= _PCAP_MAX_STEP_S

    def confirmed(self, pos: int, previous_s: int | None) -> bool:
        """A plausible header at ``pos`` followed by the end of the file or by another."""
        if not self.plausible(pos, previous_s):
            return False
        sec, _, incl, _ = self.header.unpack_from(self.data, pos)
        end = pos + 16 + incl
        return end == len(self.data) or (end < len(self.data) and self.plausible(end, sec))

    def next_record(self, pos: int, previous_s: int | None, before: int | None = None) -> int:
        """The first confirmed record header after ``pos`` and before ``before`` (the
        file's length if none)."""
        end = len(self.data) - 15 if before is None else min(before, len(self.data) - 15)
        for j in range(pos + 1, end):
            if self.confirmed(j, previous_s):
                return j
        return len(self.data)


def pcap_udp_payloads(
    path: str | Path, dst_port: int | None = None, *, skipped: list[SkippedPart] | None = None
) -> list[UdpDatagram]:
    """UDP datagrams over IPv4 in a classic libpcap file (Ethernet, optionally 802.1Q, or raw
    IP link type), optionally only those to ``dst_port``. Raises ValueError on a file that is
    not a pcap; a truncated last record is dropped. A damaged record header (a length
    beyond the snapshot length, a time a day away from its neighbours') is stepped over to
    the next believable one and counted in ``skipped``, so the rest of the file is read."""
    data = Path(path).read_bytes()
    if len(data) < 24 or data[:4] not in _PCAP_MAGIC:
        raise ValueError(f"{path}: not a libpcap file")
    endian, tick = _PCAP_MAGIC[data[:4]]
    linktype = struct.unpack_from(endian + "I", data, 20)[0]
    if linktype not in (_LINKTYPE_ETHERNET, _LINKTYPE_RAW):
        raise ValueError(f"{path}: unsupported link type {linktype}")
    records = _PcapRecords(data, endian, tick)
    out: list[UdpDatagram] = []
    pos = 24
    previous_s: int | None = None
    while pos + 16 <= len(data):
        sec, frac, incl, _ = records.header.unpack_from(data, pos)
        end = pos + 16 + incl
        if not records.confirmed(pos, previous_s):
            # Its length is wrong if a confirmed record starts inside the span it claims;
            # else the damage is in the header after it (or the file was cut there).
            nxt = records.next_record(pos, previous_s, before=end)
            if not records.plausible(pos, previous_s) or nxt < len(data):
                if nxt == len(data):
                    nxt = records.next_record(pos, previous_s)
                count_skipped(skipped, "bad pcap record header", nxt - pos)
                pos = nxt
                continue
            if end > len(data):
                count_skipped(skipped, "truncated last pcap record", len(data) - pos)
                break
        pkt = data[pos + 16 : pos + 16 + incl]
        pos += 16 + incl
        previous_s = sec
        payload = _udp_payload(pkt, linktype, dst_port)
        if payload is not None:
            t_ns = sec * 1_000_000_000 + round(frac * tick * 1e9)
            out.append(UdpDatagram(t_ns, *payload))
    if pos < len(data) < pos + 16:
        count_skipped(skipped, "truncated last pcap record", len(data) - pos)
    return out


def _udp_payload(pkt: bytes, linktype: int, dst_port: int | None) -> tuple[int, int, bytes] | None:
    """(source port, destination port, payload) of a UDP/IPv4 packet, else None."""
    ip = 0
    if linktype == _LINKTYPE_ETHERNET:
        if len(pkt) < 14:
            return None
        ethertype = int.from_bytes(pkt[12:14], "big")
        ip = 14
        if ethertype == 0x8100:  # 802.1Q VLAN tag
            ethertype = int.from_bytes(pkt[16:18], "big")
            ip = 18
        if ethertype != 0x0800:
            return None
    if len(pkt) < ip + 20 or pkt[ip] >> 4 != 4 or pkt[ip + 9] != 17:
        return None  # not IPv4, or not UDP
    ihl = (pkt[ip] & 0x0F) * 4
    udp = ip + ihl
    if len(pkt) < udp + 8:
        return None
    sport, dport, length = struct.unpack_from(">HHH", pkt, udp)
    if dst_port is not None and dport != dst_port:
        return None
    return sport, dport, pkt[udp + 8 : udp + max(length, 8)]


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


_KVH_TEXT_MODES = {"delta": 1.0, "rate": 1e-3}  # label -> degrees per printed value


def _kvh_text_line(line: str) -> bytes:
    """The frame the unit sent for one line of the test script's log; ValueError if the
    line is not one."""
    from cslam_drivers.fog.protocol import encode_kvh

    p = line.split()
    if len(p) < 9 or p[5] != "(rad):" or p[4] not in _KVH_TEXT_MODES:
        raise ValueError("not a KVH text log line")
    status = 0x77 if p[3] == "unknown" else int(p[3], 2)
    scale = _KVH_TEXT_MODES[p[4]]
    x, y, z = (math.radians(float(v) * scale) for v in p[6:9])
    delta_rad = (x, y, z)
    if not (0 <= status <= 0xFF and all(abs(d) < 1e6 for d in delta_rad)):
        raise ValueError("status or angle out of range")
    return encode_kvh(delta_rad, (0.0, 0.0, 1.0), status, int(p[1]) % 128, 30)


def _kvh_text_log_frames(text: str, skipped: list[SkippedPart]) -> list[bytes] | None:
    """Frames for the KVH test script's text lines, or None when ``text`` holds none.

    Line: const, counter, sample, status ('0b1110111' or 'unknown'), 'delta (rad):' or
    'rate (rad):' x y z, 'angle (deg):' x y z. The deltas are degrees whatever the label
    says (they sum to the angle column); the rates degrees per second, each standing for
    one millisecond (the configured 1000 Hz the script integrated them at). A line that
    is neither is skipped and counted, and the rest of the log is kept.
    """
    frames = []
    bad: list[SkippedPart] = []
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            frames.append(_kvh_text_line(line))
        except ValueError:
            count_skipped(bad, "bad KVH text line", len(line) + 1)
    if not frames or len(frames) < sum(b.count for b in bad):
        return None  # mostly not such lines: not a text log
    skipped += bad
    return frames


def load_capture(fmt: str, path: str | Path, options: CaptureOptions | None = None) -> Capture:
    """The capture in ``path`` as format ``fmt`` records or streams it."""
    o = options or CaptureOptions()
    o.validate()
    p = Path(path)
    suffix = p.suffix.lower()
    skipped: list[SkippedPart] = []
    if fmt == "tlog":
        return read_tlog_capture(p)
    if fmt == "velodyne" or suffix in (".pcap", ".cap"):
        port = o.udp_port if o.udp_port is not None else (2368 if fmt == "velodyne" else None)
        datagrams = pcap_udp_payloads(p, port, skipped=skipped)
        return Capture.from_timed(
            ((d.time_ns, d.payload) for d in datagrams), datagrams=True, utc=True, skipped=skipped
        )
    if fmt in ("cola-a", "cola-b") and suffix == ".json":
        telegrams = sick_capture_payloads(p, skipped=skipped)
        return Capture.from_timed(
            ((round(t * 1e9), b) for t, b in sorted(telegrams, key=lambda x: x[0])),
            skipped=skipped,
        )
    data = p.read_bytes()
    if fmt == "kvh" and data[:1] in (b" ", b"1"):
        frames = _kvh_text_log_frames(data.decode("ascii", errors="replace"), skipped)
        if frames is not None:
            return Capture.from_timed(
                ((i * 1_000_000, f) for i, f in enumerate(frames)),
                datagrams=False,
                skipped=skipped,
            )
    split = SPLIT_AFTER.get(fmt)
    return Capture.from_bytes(data, chunk_size=o.chunk_size, baud=o.baud, split_after=split)
