"""SensorSource: stamping through the injected clock, raw chunks, sensor names, health."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from cslam_drivers.gps.protocol import NmeaDecoder, encode_nmea
from cslam_drivers.source import SensorSource, SourceBatch
from cslam_drivers.transport import FileStream
from cslam_hil.messages import GpsFix, Stamp


class StepClock:
    """A clock that advances ``step_ns`` each time it is read (monotonic and UTC together)."""

    def __init__(self, step_ns: int) -> None:
        self.step_ns = step_ns
        self.t_ns = 0
        self.reads = 0

    def now(self) -> Stamp:
        self.t_ns += self.step_ns
        self.reads += 1
        return Stamp(self.t_ns, 1_700_000_000_000_000_000 + self.t_ns)


GGA = encode_nmea("GPGGA,123519.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,").decode()


def run_source(path: Path, clock: StepClock, chunk: int) -> tuple[list[SourceBatch], SensorSource]:
    async def scenario() -> tuple[list[SourceBatch], SensorSource]:
        source = SensorSource("gps0", FileStream(path, chunk_size=chunk), NmeaDecoder(), clock)
        batches = [b async for b in source.batches()]
        return batches, source

    return asyncio.run(scenario())


def test_messages_carry_the_clock_stamp_of_the_chunk_that_completed_them(tmp_path: Path) -> None:
    path = tmp_path / "gps.nmea"
    path.write_bytes(GGA.encode() * 10)
    clock = StepClock(100_000_000)  # 100 ms per read of the clock
    batches, source = run_source(path, clock, len(GGA))
    raws = [b.raw for b in batches if b.raw is not None]
    assert b"".join(r.data for r in raws) == path.read_bytes()
    assert [r.stamp.host_mono_ns for r in raws] == [100_000_000 * (i + 1) for i in range(10)]
    fixes = [m for b in batches for m in b.messages]
    assert len(fixes) == 10
    for i, fix in enumerate(fixes):
        assert isinstance(fix, GpsFix)
        assert fix.sensor == "gps0"
        assert fix.host_mono_ns == 100_000_000 * (i + 1)
        assert fix.host_utc_ns == 1_700_000_000_000_000_000 + fix.host_mono_ns
        assert fix.lat_deg == pytest.approx(48 + 7.038 / 60)
        assert all(r.sensor == "gps0" for r in raws)

    health = source.health()  # reads the clock once more: 100 ms after the last message
    assert health.messages == 10
    assert health.frames == 10
    assert health.parse_errors == 0
    assert health.message_rate_hz == pytest.approx(10.0)
    assert health.last_message_age_ns == 200_000_000  # the end-of-file read and health()
    assert health.bytes_in == len(GGA) * 10


def test_health_counts_parse_errors_and_resyncs(tmp_path: Path) -> None:
    bad = GGA.replace("4807.038", "4807.039")  # checksum no longer matches
    path = tmp_path / "gps.nmea"
    path.write_bytes((GGA + bad + "noise\r\n" + GGA).encode())
    batches, source = run_source(path, StepClock(1_000_000), 7)
    assert sum(len(b.messages) for b in batches) == 2
    health = source.health()
    assert health.parse_errors == 1
    assert health.error_kinds
    assert health.resyncs >= 1
    assert health.sensor == "gps0"


def test_rate_window_forgets_old_messages(tmp_path: Path) -> None:
    path = tmp_path / "gps.nmea"
    path.write_bytes(GGA.encode() * 3)
    clock = StepClock(1_000_000_000)  # one second per read
    _, source = run_source(path, clock, len(GGA))
    assert source.health().message_rate_hz == pytest.approx(1.0)
    clock.t_ns += 10_000_000_000  # ten seconds of silence: the 5 s window is empty
    health = source.health()
    assert health.message_rate_hz == 0.0
    assert health.last_message_age_ns is not None
    assert health.last_message_age_ns > 10_000_000_000


def test_source_needs_a_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="name"):
        SensorSource("", FileStream(tmp_path / "x"), NmeaDecoder(), StepClock(1))
