"""Raw device bytes out of capture files, for emulators and tests.

Capture formats are file formats, not device streams: these helpers return what the device
sent, in order, with the capture's time stamps, so an emulator can replay exactly those
bytes (UDP datagrams, TCP payloads) and a decoder can read them.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from cslam_drivers.laser.sick import sick_capture_payloads

__all__ = ["UdpDatagram", "pcap_udp_payloads", "sick_capture_payloads"]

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
