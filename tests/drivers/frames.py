"""Valid frames of every protocol, built from the documented layouts, for property tests and
the fuzz target. Each builder takes plain values so hypothesis (or a seeded RNG) can draw
them; none of this is decoder code."""

from __future__ import annotations

import json
import random
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from cslam_drivers.dvl.pd0 import Pd0Decoder, encode_pd0, parse_pd0
from cslam_drivers.dvl.pd6 import Pd6Decoder, parse_pd6_line
from cslam_drivers.dvl.waterlinked import WaterLinkedDecoder, parse_waterlinked
from cslam_drivers.fog.protocol import KvhDecoder, encode_kvh, parse_kvh
from cslam_drivers.framing import StreamDecoder
from cslam_drivers.gps.protocol import NmeaDecoder, encode_nmea, parse_nmea
from cslam_drivers.laser.sick import (
    ColaADecoder,
    ColaBDecoder,
    encode_cola_b,
    parse_cola_a,
    parse_cola_b,
)
from cslam_drivers.laser.velodyne import VelodyneDecoder, parse_velodyne
from cslam_drivers.mavlink import MavlinkDecoder, parse_mavlink
from cslam_hil.messages import Stamp

STAMP = Stamp(host_mono_ns=11, host_utc_ns=12)
nmea = encode_nmea  # the tests' name for a sentence from its body


def is_subsequence(needles: Sequence[object], hay: Sequence[object]) -> bool:
    """``needles`` stand in ``hay`` in the same order (others may stand between)."""
    it = iter(hay)
    return all(any(n == h for h in it) for n in needles)


def nmea_sentence(rng: random.Random) -> bytes:
    talker = rng.choice(["GP", "GN", "GL", "HE", "IN"])
    hh, mm, ss = rng.randrange(24), rng.randrange(60), rng.randrange(60)
    t = f"{hh:02d}{mm:02d}{ss:02d}.{rng.randrange(100):02d}"
    lat = f"{rng.randrange(90):02d}{rng.uniform(0, 59.999):07.4f}"
    lon = f"{rng.randrange(180):03d}{rng.uniform(0, 59.999):07.4f}"
    ns, ew = rng.choice("NS"), rng.choice("EW")
    kind = rng.choice(["GGA", "RMC", "VTG", "VTGold", "HDT", "ROT", "GSA", "GST", "ZDA", "PASHR"])
    if kind == "GGA":
        body = (
            f"{talker}GGA,{t},{lat},{ns},{lon},{ew},{rng.randrange(9)},{rng.randrange(13):02d},"
            f"{rng.uniform(0.5, 9):.1f},{rng.uniform(-50, 500):.1f},M,"
            f"{rng.uniform(-40, 40):.1f},M,,"
        )
    elif kind == "RMC":
        body = (
            f"{talker}RMC,{t},{rng.choice('AV')},{lat},{ns},{lon},{ew},{rng.uniform(0, 30):.2f},"
            f"{rng.uniform(0, 359.9):.1f},{rng.randrange(1, 29):02d}{rng.randrange(1, 13):02d}"
            f"{rng.randrange(100):02d},,,{rng.choice('ADEN')}"
        )
    elif kind == "VTG":
        body = f"{talker}VTG,{rng.uniform(0, 359):.1f},T,,M,{rng.uniform(0, 20):.2f},N,,K,A"
    elif kind == "VTGold":
        body = f"{talker}VTG,{rng.uniform(0, 359):.1f},,{rng.uniform(0, 20):.2f},"
    elif kind == "HDT":
        body = f"{talker}HDT,{rng.uniform(0, 359.99):.2f},T"
    elif kind == "ROT":
        body = f"{talker}ROT,{rng.uniform(-300, 300):.1f},{rng.choice('AV')}"
    elif kind == "GSA":
        prns = ",".join(str(rng.randrange(1, 33)) if i < 5 else "" for i in range(12))
        body = f"{talker}GSA,A,{rng.randrange(1, 4)},{prns},2.1,1.1,1.8"
    elif kind == "GST":
        vals = ",".join(f"{rng.uniform(0, 20):.1f}" for _ in range(7))
        body = f"{talker}GST,{t},{vals}"
    elif kind == "ZDA":
        body = f"{talker}ZDA,{t},{rng.randrange(1, 29):02d},{rng.randrange(1, 13):02d},2024,00,00"
    else:
        body = (
            f"PASHR,{t},{rng.uniform(0, 359):.2f},T,{rng.uniform(-30, 30):+.2f},"
            f"{rng.uniform(-30, 30):+.2f},{rng.uniform(-2, 2):+.2f},0.010,0.010,0.020,1,1"
        )
    return encode_nmea(body)


def pd0_ensemble(rng: random.Random) -> bytes:
    cells, beams = rng.randint(1, 20), 4
    fixed = bytearray(rng.choice([58, 59]))
    fixed[0:2] = b"\x00\x00"
    fixed[2], fixed[3] = rng.randrange(60), rng.randrange(60)
    fixed[4], fixed[5] = rng.randrange(256), rng.randrange(256)
    fixed[8], fixed[9] = beams, cells
    fixed[25] = rng.randrange(32)
    variable = bytearray(rng.choice([60, 65]))
    variable[0:2] = b"\x80\x00"
    variable[2:4] = rng.randrange(65536).to_bytes(2, "little")
    variable[4:11] = bytes([rng.randrange(100), rng.randint(1, 12), rng.randint(1, 28)])
    variable[4:11] += bytes([rng.randrange(24), rng.randrange(60), rng.randrange(60)])
    variable[10] = rng.randrange(100)
    blocks = [bytes(fixed), bytes(variable)]
    vel = struct.pack(
        f"<H{cells * beams}h", 0x0100, *(rng.randint(-5000, 5000) for _ in range(cells * beams))
    )
    blocks.append(vel)
    for bid in (0x0200, 0x0300, 0x0400):
        blocks.append(
            struct.pack("<H", bid) + bytes(rng.randrange(256) for _ in range(cells * beams))
        )
    if rng.random() < 0.7:
        bt = bytearray(rng.choice([81, 85]))
        bt[0:2] = b"\x00\x06"
        for i in range(4):
            bt[16 + 2 * i : 18 + 2 * i] = rng.randrange(65536).to_bytes(2, "little")
            v = rng.choice([-32768, rng.randint(-3000, 3000)])
            bt[24 + 2 * i : 26 + 2 * i] = v.to_bytes(2, "little", signed=True)
        blocks.append(bytes(bt))
    return encode_pd0(blocks)


def pd6_burst(rng: random.Random) -> bytes:
    def v(width: int) -> str:
        return f"{rng.randint(-9999, 9999):+{width}d}"

    good = rng.choice("AV")
    lines = [
        f":SA,{rng.uniform(-20, 20):+06.2f},{rng.uniform(-20, 20):+06.2f},"
        f"{rng.uniform(0, 359):06.2f}",
        f":TS,{rng.randrange(100):02d}{rng.randint(1, 12):02d}{rng.randint(1, 28):02d}"
        f"{rng.randrange(24):02d}{rng.randrange(60):02d}{rng.randrange(60):02d}{rng.randrange(100):02d},"
        f"35.0,{rng.uniform(-2, 30):+05.1f},{rng.uniform(0, 100):6.1f},1500.0,  0",
        f":BI,{v(6)},{v(6)},{v(6)},{v(6)},{good}",
        f":BS,{v(6)},{v(6)},{v(6)},{good}",
        f":BE,{v(6)},{v(6)},{v(6)},{good}",
        f":BD,{rng.uniform(-99, 99):+13.2f},{rng.uniform(-99, 99):+13.2f},"
        f"{rng.uniform(-9, 9):+13.2f},{rng.uniform(0, 99):7.2f},{rng.uniform(0, 9):6.2f}",
    ]
    return "".join(line + "\r\n" for line in lines).encode()


def waterlinked_line(rng: random.Random) -> bytes:
    if rng.random() < 0.3:
        obj: dict[str, object] = {
            "ts": rng.uniform(1.7e9, 1.8e9),
            "x": rng.uniform(-50, 50),
            "y": rng.uniform(-50, 50),
            "z": rng.uniform(0, 50),
            "std": rng.uniform(0, 2),
            "roll": rng.uniform(-10, 10),
            "pitch": rng.uniform(-10, 10),
            "yaw": rng.uniform(0, 360),
            "type": "position_local",
            "status": 0,
            "format": "json_v3.1",
        }
    else:
        valid = rng.random() < 0.8
        obj = {
            "time": rng.uniform(50, 200),
            "vx": rng.uniform(-2, 2),
            "vy": rng.uniform(-2, 2),
            "vz": rng.uniform(-1, 1),
            "fom": rng.uniform(0, 0.1),
            "covariance": [[rng.uniform(0, 1e-4) for _ in range(3)] for _ in range(3)],
            "altitude": rng.uniform(0.1, 50) if valid else -1.0,
            "transducers": [
                {
                    "id": i,
                    "velocity": rng.uniform(-1, 1),
                    "distance": rng.uniform(0.1, 60) if valid else -1.0,
                    "rssi": -30.0,
                    "nsd": -88.0,
                    "beam_valid": valid,
                }
                for i in range(4)
            ],
            "velocity_valid": valid,
            "status": 0,
            "time_of_validity": rng.randrange(1_700_000_000_000_000, 1_800_000_000_000_000),
            "time_of_transmission": rng.randrange(1_700_000_000_000_000, 1_800_000_000_000_000),
            "format": "json_v3.1",
            "type": "velocity",
        }
    return json.dumps(obj).encode() + b"\n"


def kvh_frame(rng: random.Random) -> bytes:
    rot = (rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01))
    acc = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-2, 2))
    return encode_kvh(
        rot, acc, rng.choice([0x77, 0x07, 0x70, 0x00]), rng.randrange(128), rng.randint(-40, 80)
    )


def scan_payload(rng: random.Random) -> tuple[bytes, bytes]:
    """An LMDscandata scan as (CoLa-B payload, CoLa-A payload) with the same content."""
    n = rng.randint(1, 60)
    start = rng.randint(-450000, 0)
    step = rng.choice([1667, 2500, 3333, 5000])
    dist = [rng.choice([0, rng.randint(1, 20000)]) for _ in range(n)]
    rssi = [rng.randrange(256) for _ in range(n)]
    with_rssi = rng.random() < 0.5
    header = [("H", 1), ("H", 1), ("I", rng.randrange(1 << 32)), ("B", 0), ("B", 0)]
    header += [("H", rng.randrange(65536)), ("H", rng.randrange(65536))]
    header += [("I", rng.randrange(1 << 32)), ("I", rng.randrange(1 << 32))]
    header += [("B", 0), ("B", 0), ("B", 0), ("B", 0), ("H", 0)]
    header += [("I", rng.choice([1500, 2500, 5000])), ("I", 360), ("H", 0)]
    binary = b"sSN LMDscandata "
    toks = ["sSN", "LMDscandata"]
    for fmt, val in header:
        binary += struct.pack(">" + fmt, val)
        toks.append(f"{val:X}")

    def channel(name: str, values: list[int], width: str) -> None:
        nonlocal binary
        binary += name.encode() + struct.pack(">ffiHH", 1.0, 0.0, start, step, n)
        binary += struct.pack(f">{n}{width}", *values)
        toks.extend(
            [name, "3F800000", "00000000", f"{start & 0xFFFFFFFF:X}", f"{step:X}", f"{n:X}"]
        )
        toks.extend(f"{x:X}" for x in values)

    binary += struct.pack(">H", 1)
    toks.append("1")
    channel("DIST1", dist, "H")
    binary += struct.pack(">H", 1 if with_rssi else 0)
    toks.append("1" if with_rssi else "0")
    if with_rssi:
        channel("RSSI1", rssi, "B")
    binary += struct.pack(">HHHHH", 0, 0, 0, 0, 0)
    toks.extend(["0"] * 5)
    return binary, " ".join(toks).encode()


def cola_b(rng: random.Random) -> bytes:
    return encode_cola_b(scan_payload(rng)[0])


def cola_a(rng: random.Random) -> bytes:
    return b"\x02" + scan_payload(rng)[1] + b"\x03"


def cola_a_from_cola_b(telegram: bytes) -> bytes:
    """Re-encode a binary LMDscandata telegram as CoLa-A tokens, field by field, from the
    documented order (an encoder written independently of the decoder)."""
    body = telegram[8:-1]
    head = b"sSN LMDscandata "
    p = len(head)
    toks: list[str] = ["sSN", "LMDscandata"]

    def take(fmt: str) -> int:
        nonlocal p
        (v,) = struct.unpack_from(">" + fmt, body, p)
        p += struct.calcsize(">" + fmt)
        return int(v)

    for fmt in ("H", "H", "I", "B", "B", "H", "H", "I", "I", "B", "B", "B", "B", "H", "I", "I"):
        toks.append(f"{take(fmt):X}")
    encoders = take("H")
    toks.append(f"{encoders:X}")
    for width in ("H", "B"):
        count = take("H")
        toks.append(f"{count:X}")
        for _ in range(count):
            toks.append(body[p : p + 5].decode())
            p += 5
            toks.append(body[p : p + 4].hex().upper())  # scale float bits
            toks.append(body[p + 4 : p + 8].hex().upper())  # offset float bits
            p += 8
            toks.append(f"{take('i') & 0xFFFFFFFF:X}")
            toks.append(f"{take('H'):X}")
            n = take("H")
            toks.append(f"{n:X}")
            toks += [f"{take(width):X}" for _ in range(n)]
    for _ in range(3):  # position, name, comment: absent in these captures
        flag = take("H")
        assert flag == 0
        toks.append("0")
    if take("H"):
        toks.append("1")
        toks += [f"{take(fmt):X}" for fmt in ("H", "B", "B", "B", "B", "B", "I")]
    else:
        toks.append("0")
    while p < len(body):
        toks.append(f"{take('H'):X}")  # event flag
    return b"\x02" + " ".join(toks).encode() + b"\x03"


def velodyne_packet(rng: random.Random) -> bytes:
    mode = rng.choice([0x37, 0x38, 0x39])
    az = rng.randrange(36000)
    out = bytearray()
    for b in range(12):
        out += b"\xff\xee" + az.to_bytes(2, "little")
        for _ in range(32):
            d = rng.choice([0, rng.randint(1, 60000)])
            out += d.to_bytes(2, "little") + bytes([rng.randrange(256)])
        if mode != 0x39 or b % 2:  # dual return: block pairs share an azimuth
            az = (az + 40) % 36000
    stamp = rng.randrange(3_600_000_000).to_bytes(4, "little")
    return bytes(out + stamp + bytes([mode, rng.choice([0x22, 0x21])]))


def mavlink_frame(rng: random.Random) -> bytes:
    """A MAVLink frame of a mapped message (v1 or v2), packed by pymavlink's generated code."""
    from pymavlink.dialects.v20 import ardupilotmega as apm

    mav = apm.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=rng.randint(0, 255))
    mav.seq = rng.randrange(256)
    kind = rng.randrange(3)
    msg: object
    if kind == 0:
        msg = apm.MAVLink_attitude_message(
            rng.randrange(1 << 32), *(rng.uniform(-3.2, 3.2) for _ in range(6))
        )
    elif kind == 1:
        msg = apm.MAVLink_gps_raw_int_message(
            rng.randrange(1 << 62),
            rng.randrange(9),
            rng.randint(-900_000_000, 900_000_000),
            rng.randint(-1_800_000_000, 1_800_000_000),
            rng.randint(-1000, 100_000),
            rng.randrange(1 << 16),
            rng.randrange(1 << 16),
            rng.randrange(1 << 16),
            rng.randrange(36_000),
            rng.randrange(256),
        )
    else:
        msg = apm.MAVLink_global_position_int_message(
            rng.randrange(1 << 32),
            rng.randint(-900_000_000, 900_000_000),
            rng.randint(-1_800_000_000, 1_800_000_000),
            rng.randint(-1000, 100_000),
            rng.randint(-1000, 100_000),
            rng.randint(-3000, 3000),
            rng.randint(-3000, 3000),
            rng.randint(-3000, 3000),
            rng.randrange(1 << 16),
        )
    return bytes(msg.pack(mav, force_mavlink1=rng.random() < 0.3))  # type: ignore[attr-defined]


@dataclass(frozen=True)
class Protocol:
    """One protocol: its frame builder, pure parser and stream decoder."""

    name: str
    frame: Callable[[random.Random], bytes]
    parse: Callable[[bytes], object]
    decoder: Callable[[], StreamDecoder]


PROTOCOLS = [
    Protocol("nmea", nmea_sentence, lambda b: parse_nmea(b, STAMP), NmeaDecoder),
    Protocol("pd0", pd0_ensemble, lambda b: parse_pd0(b, STAMP), Pd0Decoder),
    Protocol("pd6", pd6_burst, lambda b: [parse_pd6_line(x) for x in b.splitlines()], Pd6Decoder),
    Protocol(
        "waterlinked", waterlinked_line, lambda b: parse_waterlinked(b, STAMP), WaterLinkedDecoder
    ),
    Protocol("kvh", kvh_frame, lambda b: parse_kvh(b, STAMP), KvhDecoder),
    Protocol("cola-b", cola_b, lambda b: parse_cola_b(b, STAMP), ColaBDecoder),
    Protocol("cola-a", cola_a, lambda b: parse_cola_a(b, STAMP), ColaADecoder),
    Protocol("velodyne", velodyne_packet, lambda b: parse_velodyne(b, STAMP), VelodyneDecoder),
    Protocol("mavlink", mavlink_frame, parse_mavlink, MavlinkDecoder),
]


# Where a frame of each protocol starts in a stream (b"\n": one frame a line; MAVLink: cut
# by its framer, see cut_frames).
SYNC = {
    "nmea": b"\n",
    "pd0": b"\x7f\x7f",
    "pd6": b":SA,",  # a burst of lines, attitude first
    "waterlinked": b"\n",
    "gpsd_json": b"\n",
    "kvh": b"\xfe\x81\xff\x55",
    "cola-b": b"\x02\x02\x02\x02",
    "cola-a": b"\x02",
}


def cut_frames(name: str, data: bytes, decoder: Callable[[], StreamDecoder]) -> list[bytes]:
    """A capture of protocol ``name`` cut into consecutive pieces, each starting where a
    frame does (its sync pattern, where the rest decodes; MAVLink: the frames the framer
    finds, with what lies between them dropped); lines keep their end."""
    if name == "mavlink":
        from cslam_drivers.mavlink import MavlinkFramer

        return [f.raw for f in MavlinkFramer().feed(data)]
    sync = SYNC[name]
    if sync == b"\n":
        return [ln + b"\n" for ln in data.split(b"\n") if ln.strip()]

    def decodes(piece: bytes) -> bool:
        d = decoder()
        return bool(d.feed(piece, STAMP) + d.flush(STAMP)) and d.stats.errors == 0

    starts = []
    pos = data.find(sync)
    while pos >= 0:
        starts.append(pos)
        pos = data.find(sync, pos + 1)
    cuts = [s for s in starts if decodes(data[s:])]
    return [data[a:b] for a, b in zip(cuts, [*cuts[1:], len(data)], strict=True)]
