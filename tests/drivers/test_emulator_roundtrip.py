"""Emulator round trip: a source reading a pty or socket fed by the emulator yields exactly
the messages that decoding the capture directly yields, whatever the read boundaries.

Every format registered in ``cslam_drivers.formats`` with a capture here takes part; the
comparison is on every dataclass field except the host stamps and the sensor name, which
the live path sets from its clock and configuration.
"""

from __future__ import annotations

import asyncio
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from frames import cola_a_from_cola_b

from cslam_drivers import formats
from cslam_drivers.captures import load_capture
from cslam_drivers.source import SensorSource
from cslam_drivers.transport import (
    ByteStream,
    Capture,
    EmulatorOptions,
    PtyEmulator,
    SerialOptions,
    SerialStream,
    TcpClientStream,
    TcpOptions,
    TcpServerEmulator,
    UdpEmulator,
    UdpReceiver,
)
from cslam_hil.cli.jsonl import message_json
from cslam_hil.messages import Message, Stamp
from cslam_hil.runtime.clock import WallClock

TIMEOUT_S = 30.0
REPO = Path(__file__).resolve().parents[2]


def comparable(messages: list[Message]) -> list[dict[str, Any]]:
    out = []
    for m in messages:
        d = message_json(m, stamps=False)
        d.pop("sensor")
        out.append(d)
    return out


def decode_directly(fmt: str, capture: Capture) -> list[Message]:
    decoder = formats.decoder_for(fmt)
    out: list[Message] = []
    for chunk in capture:
        out += decoder.feed(chunk.data, Stamp(chunk.offset_ns, chunk.offset_ns))
    out += decoder.flush(Stamp(capture.duration_ns, capture.duration_ns))
    return out


async def decode_live(fmt: str, capture: Capture, kind: str, max_read: int) -> list[Message]:
    """Replay ``capture`` through an emulator of ``kind`` into a source, as fast as possible."""
    opts = EmulatorOptions(rate=None)
    stream: ByteStream
    emu: PtyEmulator | TcpServerEmulator | UdpEmulator
    if kind == "pty":
        # The consumer below waits for every byte itself: no lingering at the end.
        emu = PtyEmulator(capture, opts, reader_timeout_s=TIMEOUT_S, drain_quiet_s=0.0)
        await emu.start()
        stream = SerialStream(emu.path, SerialOptions(max_read=max_read))
    elif kind == "tcp":
        emu = TcpServerEmulator(capture, opts, client_timeout_s=TIMEOUT_S)
        await emu.start()
        stream = TcpClientStream("127.0.0.1", emu.port, TcpOptions(max_read=max_read))
    else:
        stream = UdpReceiver("127.0.0.1", 0)
        await stream.open()
        emu = UdpEmulator(capture, stream.local_port, opts)
        await emu.start()
    source = SensorSource("dut", stream, formats.decoder_for(fmt), WallClock())
    out: list[Message] = []
    total = capture.total_bytes

    async def consume() -> None:
        async for batch in source.batches():
            out.extend(batch.messages)
            if stream.stats.bytes_in >= total:
                return

    consumer = asyncio.ensure_future(consume())
    try:
        await asyncio.wait_for(emu.run(), TIMEOUT_S)
        await asyncio.wait_for(consumer, TIMEOUT_S)
    finally:
        consumer.cancel()
        await emu.close()
    out += source.flush()
    await source.close()
    assert stream.stats.bytes_in == total
    assert all(m.sensor == "dut" for m in out)
    assert stream.stats.disconnects == 0
    return out


def head(capture: Capture, n: int) -> Capture:
    return Capture(capture.chunks[:n], capture.timed, capture.datagrams, capture.start_utc_ns)


# (format, file under the shared data folder or tests/data, chunks to keep or None for all)
CASES: list[tuple[str, str, int | None]] = [
    ("nmea", "shared:nmea_gpsd_logs/quectel-L70.log", None),
    ("nmea", "shared:nmea_gpsd_logs/bundg_zeus_9.log", None),
    ("nmea", "shared:nmea_gpsd_logs/ac12_binary.log", None),
    ("nmea", "shared:mavlink/ardusub/nmea_log.txt", None),
    ("pd0", "shared:rdi_pd0/ooi_glider_explorer_dvl/LA100204.PD0", None),
    ("pd0", "shared:rdi_pd0/ooi_glider_explorer_dvl/LB180210_3_corrupted.PD0", None),
    ("pd0", "shared:rdi_pd0/ooi_moored_adcp/ADCP_CCE1T_20.000", None),
    ("pd0", "shared:rdi_pd0/oce/adp_rdi.000", None),
    ("pd6", "repo:tests/data/pd6/good.txt", None),
    ("waterlinked", "repo:tests/data/waterlinked/good.jsonl", None),
    ("kvh", "shared:kvh_fog_1750/kvh_direct_imu_delta.log", 1500),
    ("cola-a", "cola-a-from:sick_cola/20210302_lms111.pcapng.json", None),
    ("cola-b", "shared:sick_cola/20210302_lms111.pcapng.json", 120),
    ("velodyne", "shared:velodyne_pcap/velodyne_vlp16_example.pcap", None),
    ("tlog", "shared:mavlink/ardusub/small.tlog", 4000),
]


def case_capture(fmt: str, where: str, keep: int | None, shared: Callable[[], Path]) -> Capture:
    if fmt not in formats.DECODERS:
        pytest.skip(f"no decoder registered for {fmt!r} yet")
    root, rel = where.split(":", 1)
    if root == "cola-a-from":
        return cola_a_capture(shared() / rel)
    path = (shared() if root == "shared" else REPO) / rel
    if not path.is_file():
        pytest.skip(f"{path} not present")
    capture = load_capture(fmt, path)
    return capture if keep is None else head(capture, keep)


def cola_a_capture(cola_b_json: Path) -> Capture:
    """Scans of a real CoLa-B session re-encoded as CoLa-A telegrams (with the CoLa-A encoder
    of the SICK tests), as an untimed stream."""
    telegrams = [c.data for c in load_capture("cola-b", cola_b_json)]
    scans = [t for t in telegrams if t[8:24] == b"sSN LMDscandata "][:30]
    return Capture.from_bytes(b"".join(cola_a_from_cola_b(t) for t in scans), split_after=b"\x03")


@pytest.fixture
def shared(request: pytest.FixtureRequest) -> Callable[[], Path]:
    def get() -> Path:
        path: Path = request.getfixturevalue("shared_data")
        return path

    return get


@pytest.mark.parametrize(("fmt", "where", "keep"), CASES, ids=[c[1].split("/")[-1] for c in CASES])
def test_pty_round_trip_with_random_boundaries(
    fmt: str, where: str, keep: int | None, shared: Callable[[], Path]
) -> None:
    capture = case_capture(fmt, where, keep, shared)
    expected = comparable(decode_directly(fmt, capture))
    assert expected, "a round trip of nothing proves nothing"
    got = comparable(asyncio.run(decode_live(fmt, capture, "pty", 4096)))
    assert got == expected
    if not capture.datagrams:
        rng = random.Random(hash(where) & 0xFFFF)
        split = capture.rechunked(rng, max_size=61)
        got_split = comparable(asyncio.run(decode_live(fmt, split, "pty", rng.randint(1, 13))))
        assert got_split == expected


@pytest.mark.parametrize(
    ("fmt", "where", "keep"),
    [c for c in CASES if c[0] in ("nmea", "pd0", "tlog", "waterlinked", "cola-b")],
    ids=lambda v: str(v).split("/")[-1] if isinstance(v, str) else str(v),
)
def test_tcp_round_trip_with_small_reads(
    fmt: str, where: str, keep: int | None, shared: Callable[[], Path]
) -> None:
    capture = case_capture(fmt, where, keep, shared)
    expected = comparable(decode_directly(fmt, capture))
    assert expected
    got = comparable(asyncio.run(decode_live(fmt, capture, "tcp", 29)))
    assert got == expected


@pytest.mark.parametrize(
    ("fmt", "where", "keep"),
    [c for c in CASES if c[0] in ("tlog", "velodyne") or c[1].endswith("quectel-L70.log")],
    ids=lambda v: str(v).split("/")[-1] if isinstance(v, str) else str(v),
)
def test_udp_round_trip_one_chunk_per_datagram(
    fmt: str, where: str, keep: int | None, shared: Callable[[], Path]
) -> None:
    capture = case_capture(fmt, where, keep, shared)
    expected = comparable(decode_directly(fmt, capture))
    assert expected
    got = comparable(asyncio.run(decode_live(fmt, capture, "udp", 65536)))
    assert got == expected


def test_mavlink_over_udp_yields_gps_attitude_and_position(shared: Callable[[], Path]) -> None:
    capture = case_capture("tlog", "shared:mavlink/ardusub/small.tlog", 4000, shared)
    got = asyncio.run(decode_live("tlog", capture, "udp", 65536))
    kinds = {type(m).__name__ for m in got}
    assert {"GpsFix", "Attitude", "GlobalPosition", "LocalPosition"} <= kinds
