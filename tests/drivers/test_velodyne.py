"""Velodyne packets from the shared pcaps: points, rings, timing, revolutions, 2D slice."""

from __future__ import annotations

import itertools
import math
import random
import struct
from pathlib import Path

import numpy as np
import pytest

from cslam_drivers.captures import pcap_udp_payloads
from cslam_drivers.framing import ParseError
from cslam_drivers.laser.velodyne import (
    DATA_PORT,
    POSITION_PORT,
    VelodyneDecoder,
    horizontal_scan,
    parse_velodyne,
)
from cslam_hil.messages import LaserScan, Message, PointCloud, Stamp

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

STAMP = Stamp(host_mono_ns=9, host_utc_ns=10)
VLP16_ELEVATIONS = (-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15)


def _datagrams(shared: Path, name: str) -> list[bytes]:
    return [d.payload for d in pcap_udp_payloads(shared / "velodyne_pcap" / name)]


def test_pcap_reader_finds_data_and_position_packets(shared_data: Path) -> None:
    grams = pcap_udp_payloads(shared_data / "velodyne_pcap" / "velodyne_vlp16.pcap")
    assert sum(g.dst_port == DATA_PORT for g in grams) == 84
    assert sum(g.dst_port == POSITION_PORT for g in grams) == 16
    assert {len(g.payload) for g in grams if g.dst_port == DATA_PORT} == {1206}
    assert {len(g.payload) for g in grams if g.dst_port == POSITION_PORT} == {512}
    assert all(b.time_ns >= a.time_ns for a, b in itertools.pairwise(grams))
    with pytest.raises(ValueError, match="pcap"):
        pcap_udp_payloads(shared_data / "velodyne_pcap" / "SOURCE.txt")


@pytest.mark.parametrize("name", ["velodyne_vlp16.pcap", "velodyne_vlp16_example.pcap"])
def test_packet_period_is_vlp16_firing_timing(shared_data: Path, name: str) -> None:
    # 12 blocks x 2 firings x 55.296 µs = 1327.1 µs per packet for a VLP-16 (an HDL-32E
    # would take 12 x 46.08 = 553 µs): both files are VLP-16 data, whatever byte 1205 says.
    data = [p for p in _datagrams(shared_data, name) if len(p) == 1206]
    stamps = [struct.unpack_from("<I", p, 1200)[0] for p in data]
    steps = np.diff(stamps)
    assert np.all(np.abs(steps - 1327.1) <= 1.0)


@pytest.mark.parametrize(
    ("name", "product_model", "positions"),
    [("velodyne_vlp16.pcap", "HDL-32E", 16), ("velodyne_vlp16_example.pcap", "VLP-16", 0)],
)
def test_pcaps_decode_without_errors_and_the_same_whatever_the_chunking(
    shared_data: Path, name: str, product_model: str, positions: int
) -> None:
    grams = _datagrams(shared_data, name)
    dec = VelodyneDecoder()
    whole: list[Message] = []
    for g in grams:
        whole += dec.feed(g, STAMP)
    whole += dec.flush(STAMP)
    assert dec.stats.frames == 84
    assert dec.stats.errors == 0
    assert dec.stats.resyncs == 0
    assert dec.position_packets == positions
    assert all(isinstance(m, PointCloud) and m.model == product_model for m in whole)
    stream = b"".join(grams)
    rng = random.Random(name)
    chunked = VelodyneDecoder()
    out: list[Message] = []
    pos = 0
    while pos < len(stream):
        step = rng.randint(1, 3000)
        out += chunked.feed(stream[pos : pos + step], STAMP)
        pos += step
    out += chunked.flush(STAMP)
    assert out == whole
    assert chunked.stats == dec.stats


def test_points_follow_the_manual_geometry(shared_data: Path) -> None:
    packet = next(p for p in _datagrams(shared_data, "velodyne_vlp16_example.pcap"))
    assert _assert_manual_geometry(packet, parse_velodyne(packet, STAMP))


def test_repository_capture_packets_follow_the_manual_geometry(test_data: Path) -> None:
    # tests/data/velodyne: the first 14 records of velodyne_vlp16.pcap, whose product byte
    # says HDL-32E (its timing is a VLP-16's: test_packet_period_is_vlp16_firing_timing).
    grams = pcap_udp_payloads(test_data / "velodyne" / "good.pcap")
    assert [len(g.payload) for g in grams].count(512) == 1
    assert {g.dst_port for g in grams} == {DATA_PORT, POSITION_PORT}
    data = [g.payload for g in grams if g.dst_port == DATA_PORT]
    assert len(data) == 13
    assert all(p[1205] == 0x21 for p in data)
    by_hand = [_assert_manual_geometry(p, parse_velodyne(p, STAMP, "VLP-16")) for p in data]
    assert sum(by_hand) >= 5
    stamps = np.diff([struct.unpack_from("<I", p, 1200)[0] for p in data])
    assert np.all(np.abs(stamps - 1327.1) <= 1.0)


def _assert_manual_geometry(packet: bytes, cloud: PointCloud) -> bool:
    """Check ``packet``'s points against the manual's geometry; True if its first return
    (block 0, laser 0) was there to be checked by hand too."""
    assert cloud.model == "VLP-16"
    # Every point sits on its laser's elevation cone.
    elev = np.degrees(np.arctan2(cloud.z_m, np.hypot(cloud.x_m, cloud.y_m)))
    ring_elev = np.array(sorted(VLP16_ELEVATIONS), dtype=np.float64)[cloud.ring]
    np.testing.assert_allclose(elev, ring_elev, atol=1e-3)
    # Block 0, laser 0 by hand: distance in 2 mm units, azimuth in 0.01 degree clockwise
    # from forward, elevation -15 degrees.
    (az_raw,) = struct.unpack_from("<H", packet, 2)
    (d_raw,) = struct.unpack_from("<H", packet, 4)
    # Returns with distance 0 are dropped: the count is the non-zero distances.
    dists = np.frombuffer(packet, np.uint8, 1200).reshape(12, 100)[:, 4:]
    raw = dists.reshape(12, 32, 3)[:, :, :2].copy().view("<u2")[..., 0]
    assert len(cloud) == int(np.count_nonzero(raw))
    assert cloud.sensor_time_us == struct.unpack_from("<I", packet, 1200)[0]
    if d_raw == 0:
        return False
    r = d_raw * 0.002
    alpha = math.radians(az_raw / 100.0)
    omega = math.radians(-15.0)
    expected = (r * math.cos(omega) * math.cos(alpha), -r * math.cos(omega) * math.sin(alpha))
    assert (float(cloud.x_m[0]), float(cloud.y_m[0])) == pytest.approx(expected, abs=1e-5)
    assert float(cloud.z_m[0]) == pytest.approx(r * math.sin(omega), abs=1e-5)
    assert int(cloud.time_offset_ns[0]) == 0
    return True


def test_revolutions_and_horizontal_slice(shared_data: Path) -> None:
    grams = _datagrams(shared_data, "velodyne_vlp16_example.pcap")
    dec = VelodyneDecoder(per_revolution=True, slice_scan=True)
    out: list[Message] = []
    for g in grams:
        out += dec.feed(g, STAMP)
    out += dec.flush(STAMP)
    # 84 packets x 12 blocks x 0.4 degrees = 403 degrees from 234 degrees: the turn boundary
    # (azimuth 0, straight ahead) falls inside a packet, which is split there.
    clouds = [m for m in out if isinstance(m, PointCloud)]
    scans = [m for m in out if isinstance(m, LaserScan)]
    assert len(clouds) == len(scans) == 2
    first, second = (np.degrees(-c.azimuth_rad.astype(np.float64)) % 360.0 for c in clouds)
    assert first.min() > 233.5
    assert first.max() < 360.0
    assert second.min() < 0.5
    assert second.max() < 278.0
    assert len(clouds[0]) + len(clouds[1]) == 31630
    turn = clouds[1]
    assert np.all(np.diff(turn.time_offset_ns[turn.ring == 0]) > 0)
    scan = scans[1]
    assert scan.ranges_m.shape == (1800,)
    # Each bin holds the nearest horizontal range of the -1 degree ring's points in it.
    ring = sorted(VLP16_ELEVATIONS).index(-1)
    sel = turn.ring == ring
    x = turn.x_m[sel].astype(np.float64)
    y = turn.y_m[sel].astype(np.float64)
    bins = np.floor((np.arctan2(y, x) + math.pi) / scan.angle_increment_rad).astype(int) % 1800
    for b in np.unique(bins)[::50]:
        assert scan.ranges_m[b] == pytest.approx(np.hypot(x, y)[bins == b].min(), rel=1e-6)
    assert np.count_nonzero(np.isfinite(scan.ranges_m)) == len(np.unique(bins))
    assert horizontal_scan(turn) == scan


def test_model_override_and_bad_packets(shared_data: Path) -> None:
    packet = next(p for p in _datagrams(shared_data, "velodyne_vlp16.pcap") if len(p) == 1206)
    assert parse_velodyne(packet, STAMP).model == "HDL-32E"
    assert parse_velodyne(packet, STAMP, "VLP-16").model == "VLP-16"
    with pytest.raises(ParseError, match="FF EE"):
        parse_velodyne(packet[:100] + b"\x00" + packet[101:], STAMP)
    with pytest.raises(ParseError, match="1206"):
        parse_velodyne(packet[:-1], STAMP)
    with pytest.raises(ValueError, match="model"):
        VelodyneDecoder(model="VLP-32")


def test_dual_return_block_pairs_share_azimuth_and_firing_time() -> None:
    # Dual-return mode (0x39): blocks 2k and 2k+1 are the strongest and last returns of the
    # same firing, so their points share azimuth and time.
    out = bytearray()
    for b in range(12):
        out += b"\xff\xee" + (1000 + 40 * (b // 2)).to_bytes(2, "little")
        for laser in range(32):
            d = 5000 + 10 * laser + (b % 2)  # last return 2 mm further
            out += d.to_bytes(2, "little") + bytes([b])
    packet = bytes(out) + (123_456).to_bytes(4, "little") + bytes([0x39, 0x22])
    cloud = parse_velodyne(packet, STAMP)
    assert len(cloud) == 12 * 32
    a = cloud.azimuth_rad.reshape(12, 32)
    t = cloud.time_offset_ns.reshape(12, 32)
    np.testing.assert_array_equal(a[0::2], a[1::2])
    np.testing.assert_array_equal(t[0::2], t[1::2])
    # Second firing of a block: half-way (55.296 of 110.592 µs) to the next pair's azimuth.
    assert float(np.degrees(-a[0, 16])) == pytest.approx(10.0 + 0.2, abs=1e-4)
    assert int(t[2, 0]) == 110_592
    assert cloud.sensor_time_us == 123_456
