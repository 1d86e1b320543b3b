"""Hostile lines and frames spliced into a real capture of every format the daemon decodes,
fed in seeded random chunks: wrong checksums, valid checksums over absurd or non-finite
values, false headers with huge lengths, lines longer than any sensor's, NULs, broken
UTF-8, JSON of the wrong shape or nested too deep. The decoder never raises, counts what it
cannot use, and decodes every frame of the capture, the ones right behind the hostile bytes
included. (The formats' own tests check the values; the fuzzers check random mutations.)"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from frames import STAMP, cut_frames, is_subsequence

from cslam_drivers.captures import pcap_udp_payloads
from cslam_drivers.dvl.pd0 import encode_pd0
from cslam_drivers.fog.protocol import HEADER as KVH_HEADER
from cslam_drivers.formats import decoder_for
from cslam_drivers.gps.protocol import encode_nmea
from cslam_drivers.laser.sick import encode_cola_b
from cslam_hil.messages import Message

DATA = Path(__file__).resolve().parents[1] / "data"
CORPUS = DATA / "fuzz"


def _over_long_sentence(body: str) -> bytes:
    """A sentence with a right checksum, longer than NMEA allows (encode_nmea refuses)."""
    checksum = 0
    for c in body.encode():
        checksum ^= c
    return f"${body}*{checksum:02X}\r\n".encode()


# Bad in any line format.
_ANY_LINE = [
    b"\x00" * 64 + b"\n",
    "\udcff garbage \u00fc\n".encode(errors="surrogateescape"),
    b"\xff\xfe\xfd" * 30 + b"\r\n",
    b"A" * 20_000 + b"\n",  # longer than any sensor's line
    b"\r\n\r\n\n",
]
_JSON = [
    b"[" * 5000 + b"]" * 5000 + b"\n",
    b'{"class": "TPV", "lat": "x", "lon": 1e400, "time": 7}\n',
    b'{"type": "velocity", "vx": ' + b"9" * 5000 + b"}\n",
    b"{" + b'"a":' * 3000 + b"1}\n",
    b"null\n",
]
HOSTILE: dict[str, list[bytes]] = {
    "nmea": [
        *_ANY_LINE,
        b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*FF\r\n",
        encode_nmea("GPGGA,999999,9999.999,N,99999.999,E,1,99,0.9,1e400,M,,M,,"),
        _over_long_sentence("GPRMC," + "," * 400),
        encode_nmea("HEHDT,nan,T"),
        encode_nmea("GPZDA,250000.00,45,13,99999,00,00"),
    ],
    "pd6": [
        *_ANY_LINE,
        b":BI,+99999999999999999999,+0,+0,+0,A\r\n",
        b":SA,nan,inf,-inf\r\n",
        b":TS,99999999999999,35.0,+12.5,  10.0,1500.0,  0\r\n",
    ],
    "waterlinked": [
        *_ANY_LINE,
        *_JSON,
        *(p.read_bytes() for p in sorted((CORPUS / "waterlinked").glob("bug-*"))),
    ],
    "gpsd_json": [
        *_ANY_LINE,
        *_JSON,
        b'{"class":"SKY","satellites":5}\n',
        b'{"class":"TPV","mode":3,"lat":1' + b"0" * 400 + b',"lon":1}\n',  # no float
    ],
    "cola-a": [
        b"\x02sSN LMDscandata " + b"FFFFFFFF " * 50 + b"\x03",
        b"\x02" + b"A" * 20_000 + b"\x03",
        b"\x02\x03\x02\x02\x03",
        b"\x02sSN LMDscandata 1 1 ZZ\x03",
    ],
    "pd0": [
        b"\x7f\x7f\xfe\xff\x00\x01\x08\x00",  # a false header with a huge length
        encode_pd0([b"\x00\x00" + bytes(57), b"\x80\x00" + bytes(63)]),  # cells = 0
        b"\x7f\x7f" + bytes(range(100)),
    ],
    "cola-b": [
        b"\x02\x02\x02\x02\x00\x10\x00\x00",  # a false header with a huge length
        encode_cola_b(b"sSN LMDscandata " + bytes(40)),  # valid checksum, cut telegram
        b"\x02\x02\x02\x02\x00\x00\x00\x05sSN X\x00",
    ],
    "kvh": [KVH_HEADER + bytes(range(30)), KVH_HEADER * 20, KVH_HEADER[:3]],
    "mavlink": [
        b"\xfd\xff" + bytes(40),  # a v2 start claiming 255 bytes
        b"\xfe\x09\x00\x01\x01\x00" + bytes(9) + b"\x00\x00",  # HEARTBEAT with a bad CRC
        b"\xfd" * 300,
    ],
}
CAPTURES = {
    "nmea": "nmea/good.log",
    "pd6": "pd6/good.txt",
    "waterlinked": "waterlinked/good.jsonl",
    "gpsd_json": "gpsd_json/good.jsonl",
    "cola-a": "cola-a/good.txt",
    "pd0": "pd0/good.pd0",
    "cola-b": "cola-b/good.bin",
    "kvh": "kvh/good.bin",
    "mavlink": "mavlink/good.bin",
}


def _decode_chunked(fmt: str, data: bytes, rng: random.Random) -> tuple[list[Message], object]:
    dec = decoder_for(fmt)
    out: list[Message] = []
    pos = 0
    while pos < len(data):
        n = rng.choice([1, 7, 64, 511, 4096])
        out += dec.feed(data[pos : pos + n], STAMP)
        pos += n
    out += dec.flush(STAMP)
    return out, dec.stats


@pytest.mark.parametrize("fmt", list(CAPTURES))
def test_hostile_lines_between_real_frames_cost_nothing_else(
    fmt: str, fault_rng: random.Random
) -> None:
    frames = cut_frames(fmt, (DATA / CAPTURES[fmt]).read_bytes(), lambda: decoder_for(fmt))
    assert len(frames) >= 2
    clean_dec = decoder_for(fmt)
    clean = clean_dec.feed(b"".join(frames), STAMP) + clean_dec.flush(STAMP)
    assert clean
    # Every hostile input goes in at a random frame boundary, the first one at the start.
    stream = list(frames)
    hostile = HOSTILE[fmt]
    for k, bad in enumerate(hostile):
        stream.insert(0 if k == 0 else fault_rng.randrange(len(stream) + 1), bad)
    got, stats = _decode_chunked(fmt, b"".join(stream), fault_rng)
    assert is_subsequence(clean, got), f"{fmt}: frames lost behind hostile input"
    assert len(got) <= len(clean) + len(hostile)  # at most one message from each
    assert stats.errors + stats.resyncs + stats.skipped_bytes > 0  # type: ignore[attr-defined]


def test_hostile_velodyne_datagrams_between_real_packets(fault_rng: random.Random) -> None:
    packets = [d.payload for d in pcap_udp_payloads(DATA / "velodyne" / "good.pcap")]
    hostile = [
        bytes(1205),
        b"\xff" * 1206,
        packets[0][:600],
        packets[0] + packets[0],
        b"",
    ]
    clean_dec = decoder_for("velodyne")
    clean = [m for p in packets for m in clean_dec.feed(p, STAMP)] + clean_dec.flush(STAMP)
    assert clean
    stream = list(packets)
    for bad in hostile:
        stream.insert(fault_rng.randrange(len(stream) + 1), bad)
    dec = decoder_for("velodyne")
    got = [m for p in stream for m in dec.feed(p, STAMP)] + dec.flush(STAMP)
    assert len(got) >= len(clean) - 1  # a turn split by a hostile packet may end early
    assert dec.stats.errors + dec.stats.skipped_bytes > 0
