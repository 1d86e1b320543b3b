"""Transports against real ptys and 127.0.0.1 sockets: reopen, reconnect, datagrams, timing."""

from __future__ import annotations

import asyncio
import itertools
import os
import time
from pathlib import Path

import pytest

from cslam_drivers.transport import (
    Capture,
    CaptureChunk,
    EmulatorOptions,
    FileStream,
    PtyEmulator,
    ReconnectPolicy,
    SerialOptions,
    SerialStream,
    TcpClientStream,
    TcpOptions,
    TcpServerEmulator,
    TransportClosedError,
    UdpEmulator,
    UdpReceiver,
)

FAST = ReconnectPolicy(initial_delay_s=0.02, max_delay_s=0.1, open_timeout_s=1.0)
TIMEOUT_S = 10.0


def lines(prefix: str, n: int) -> bytes:
    return b"".join(f"{prefix},{i:04d}\r\n".encode() for i in range(n))


async def read_exactly(stream: SerialStream | TcpClientStream | UdpReceiver, n: int) -> bytes:
    got = bytearray()
    while len(got) < n:
        got += await asyncio.wait_for(stream.read(), timeout=TIMEOUT_S)
    return bytes(got)


async def play_and_read(emu: PtyEmulator, stream: SerialStream, n: int) -> bytes:
    """Play ``emu`` while ``stream`` reads ``n`` bytes (the emulator waits for the reader)."""
    play = asyncio.ensure_future(emu.run())
    got = await read_exactly(stream, n)
    await asyncio.wait_for(play, TIMEOUT_S)
    return got


def test_capture_from_bytes_is_timed_like_a_serial_line() -> None:
    data = b"A" * 100 + b"\n" + b"B" * 49 + b"\n"
    cap = Capture.from_bytes(data, baud=9600, split_after=b"\n")
    assert [len(c.data) for c in cap] == [101, 50]
    # 50 more bytes at 10 bits per byte and 9600 bit/s arrive 50 * 10 / 9600 s later.
    assert cap.chunks[1].offset_ns == round(50 * 10 * 1e9 / 9600)
    assert cap.data() == data
    assert not cap.timed


def test_capture_rejects_offsets_going_back() -> None:
    with pytest.raises(ValueError, match="decrease"):
        Capture((CaptureChunk(5, b"a"), CaptureChunk(1, b"b")), timed=True)


def test_capture_from_timed_holds_a_stepped_back_clock() -> None:
    cap = Capture.from_timed([(1_000, b"a"), (3_000, b"b"), (2_000, b"c")], utc=True)
    assert [c.offset_ns for c in cap] == [0, 2_000, 2_000]
    assert cap.start_utc_ns == 1_000


def test_serial_stream_reopens_a_port_that_disappears_and_comes_back(tmp_path: Path) -> None:
    link = tmp_path / "ttyGPS0"
    first, second = lines("$FIRST", 50), lines("$SECOND", 70)

    async def scenario() -> tuple[bytes, bytes, SerialStream, str, str]:
        opts = EmulatorOptions(rate=None)
        stream = SerialStream(str(link), SerialOptions(baudrate=4800, reconnect=FAST))
        async with PtyEmulator(Capture.from_bytes(first), opts, link_path=link) as emu1:
            assert isinstance(emu1, PtyEmulator)
            got1 = await play_and_read(emu1, stream, len(first))
            old_device = emu1.slave_path
        # The device is gone now (pty hung up, symlink dangling): the next read fails,
        # the stream retries while nothing is there, then finds the new device.
        pending = asyncio.ensure_future(read_exactly(stream, len(second)))
        await asyncio.sleep(0.2)
        assert not pending.done()
        async with PtyEmulator(Capture.from_bytes(second), opts, link_path=link) as emu2:
            assert isinstance(emu2, PtyEmulator)
            await asyncio.wait_for(emu2.run(), TIMEOUT_S)
            got2 = await pending
            new_device = emu2.slave_path
        await stream.close()
        return got1, got2, stream, old_device, new_device

    got1, got2, stream, old_device, new_device = asyncio.run(scenario())
    assert got1 == first
    assert got2 == second
    assert old_device.startswith("/dev/")
    assert new_device.startswith("/dev/")
    assert stream.stats.connects == 2
    assert stream.stats.reconnects == 1
    assert stream.stats.disconnects == 1
    assert stream.stats.failed_opens >= 1  # it tried while the port was absent
    assert stream.stats.bytes_in == len(first) + len(second)


def test_serial_stream_waits_for_a_port_that_does_not_exist_yet(tmp_path: Path) -> None:
    link = tmp_path / "ttyLATE"
    data = lines("$LATE", 20)

    async def scenario() -> tuple[bytes, int]:
        stream = SerialStream(str(link), SerialOptions(reconnect=FAST))
        pending = asyncio.ensure_future(read_exactly(stream, len(data)))
        await asyncio.sleep(0.15)
        async with PtyEmulator(Capture.from_bytes(data), EmulatorOptions(rate=None), link) as e:
            await asyncio.wait_for(e.run(), TIMEOUT_S)
            got = await pending
        await stream.close()
        return got, stream.stats.failed_opens

    got, failed = asyncio.run(scenario())
    assert got == data
    assert failed >= 2


def test_close_wakes_a_pending_read(tmp_path: Path) -> None:
    async def scenario() -> float:
        stream = SerialStream(str(tmp_path / "absent"), SerialOptions(reconnect=FAST))
        pending = asyncio.ensure_future(stream.read())
        await asyncio.sleep(0.05)
        t0 = time.monotonic()
        await stream.close()
        with pytest.raises(TransportClosedError):
            await asyncio.wait_for(pending, timeout=TIMEOUT_S)
        return time.monotonic() - t0

    assert asyncio.run(scenario()) < 1.0


def test_tcp_client_reconnects_when_the_server_restarts() -> None:
    first, second = lines("$A", 300), lines("$B", 200)

    async def scenario() -> tuple[bytes, bytes, TcpClientStream]:
        opts = EmulatorOptions(rate=None)
        async with TcpServerEmulator(Capture.from_bytes(first), opts, client_timeout_s=5) as s1:
            port = s1.port
            stream = TcpClientStream("127.0.0.1", port, TcpOptions(max_read=97, reconnect=FAST))
            await stream.open()
            await s1.run()
            got1 = await read_exactly(stream, len(first))
        # Server down: reads wait and retry; a new server on the same port takes over.
        pending = asyncio.ensure_future(read_exactly(stream, len(second)))
        await asyncio.sleep(0.2)
        s2 = TcpServerEmulator(Capture.from_bytes(second), opts, port=port, client_timeout_s=5)
        async with s2:
            await s2.run()
            got2 = await pending
        await stream.close()
        return got1, got2, stream

    got1, got2, stream = asyncio.run(scenario())
    assert got1 == first
    assert got2 == second
    assert stream.stats.reconnects == 1
    assert stream.stats.disconnects == 1
    assert stream.stats.failed_opens >= 1


def test_tcp_reads_are_at_most_max_read() -> None:
    data = lines("$C", 100)

    async def scenario() -> list[bytes]:
        async with TcpServerEmulator(Capture.from_bytes(data), EmulatorOptions(rate=None)) as srv:
            stream = TcpClientStream("127.0.0.1", srv.port, TcpOptions(max_read=13))
            await stream.open()
            await srv.run()
            chunks = []
            while sum(map(len, chunks)) < len(data):
                chunks.append(await asyncio.wait_for(stream.read(), TIMEOUT_S))
            await stream.close()
            return chunks

    chunks = asyncio.run(scenario())
    assert b"".join(chunks) == data
    assert max(map(len, chunks)) <= 13


def test_udp_receiver_keeps_datagram_boundaries() -> None:
    datagrams = [bytes([i]) * (1 + (i * 37) % 1400) for i in range(200)]
    cap = Capture.from_timed(((i * 1000, d) for i, d in enumerate(datagrams)), datagrams=True)

    async def scenario() -> list[bytes]:
        async with UdpReceiver("127.0.0.1", 0) as rx:
            assert isinstance(rx, UdpReceiver)
            emu = UdpEmulator(cap, rx.local_port, EmulatorOptions(rate=None))
            async with emu:
                await emu.run()
                got = [await asyncio.wait_for(rx.read(), TIMEOUT_S) for _ in datagrams]
            assert rx.stats.dropped_chunks == 0
            return got

    assert asyncio.run(scenario()) == datagrams


def test_udp_receiver_drops_oldest_when_the_reader_falls_behind() -> None:
    from cslam_drivers.transport import UdpOptions

    async def scenario() -> tuple[list[bytes], int]:
        rx = UdpReceiver("127.0.0.1", 0, UdpOptions(queue_datagrams=5))
        await rx.open()
        cap = Capture.from_timed((i, bytes([i])) for i in range(20))
        async with UdpEmulator(cap, rx.local_port, EmulatorOptions(rate=None)) as emu:
            await emu.run()
        await asyncio.sleep(0.1)
        got = [await rx.read() for _ in range(5)]
        await rx.close()
        return got, rx.stats.dropped_chunks

    got, dropped = asyncio.run(scenario())
    assert got == [bytes([i]) for i in range(15, 20)]
    assert dropped == 15


def test_emulator_keeps_recorded_timing_scaled_by_rate(tmp_path: Path) -> None:
    offsets_ms = [0, 100, 150, 400]
    cap = Capture.from_timed((t * 1_000_000, f"${i}\n".encode()) for i, t in enumerate(offsets_ms))

    async def scenario(rate: float | None) -> list[float]:
        """Arrival time of each chunk's last byte, relative to the first chunk's."""
        ends = list(itertools.accumulate(len(c.data) for c in cap))
        async with PtyEmulator(cap, EmulatorOptions(rate=rate)) as emu:
            assert isinstance(emu, PtyEmulator)
            stream = SerialStream(emu.path)
            await stream.open()
            play = asyncio.ensure_future(emu.run())
            arrivals: list[float] = []
            got = 0
            while len(arrivals) < len(ends):
                got += len(await asyncio.wait_for(stream.read(), TIMEOUT_S))
                now = time.monotonic()
                arrivals += [now] * sum(1 for e in ends[len(arrivals) :] if e <= got)
            await play
            await stream.close()
        return [(t - arrivals[0]) * 1000 for t in arrivals]

    at_2x = asyncio.run(scenario(2.0))
    for measured, recorded in zip(at_2x, offsets_ms, strict=True):
        assert measured == pytest.approx(recorded / 2, abs=25)
    fast = asyncio.run(scenario(None))
    assert fast[-1] < 50  # as fast as possible: no waiting for the recorded 400 ms


def test_file_stream_ends_with_empty_read(tmp_path: Path) -> None:
    path = tmp_path / "log.bin"
    data = os.urandom(10_000)
    path.write_bytes(data)

    async def scenario() -> list[bytes]:
        out = []
        async with FileStream(path, chunk_size=3000) as f:
            while chunk := await f.read():
                out.append(chunk)
        return out

    chunks = asyncio.run(scenario())
    assert [len(c) for c in chunks] == [3000, 3000, 3000, 1000]
    assert b"".join(chunks) == data


def test_options_validate() -> None:
    with pytest.raises(ValueError, match="baudrate"):
        SerialOptions(baudrate=0).validate()
    with pytest.raises(ValueError, match="backoff"):
        ReconnectPolicy(backoff=0.5).validate()
    with pytest.raises(ValueError, match="rate"):
        EmulatorOptions(rate=0.0).validate()
    with pytest.raises(ValueError, match="port"):
        TcpClientStream("127.0.0.1", 0)


def test_close_wakes_reads_waiting_on_open_links() -> None:
    async def scenario() -> tuple[float, float]:
        # A pty that never sends, and a TCP server that accepts and never sends.
        quiet = Capture.from_timed([(0, b"x")])
        async with PtyEmulator(quiet, EmulatorOptions(rate=None)) as emu:
            assert isinstance(emu, PtyEmulator)
            serial_stream = SerialStream(emu.path)
            await serial_stream.open()
            pending = asyncio.ensure_future(serial_stream.read())
            await asyncio.sleep(0.05)
            t0 = time.monotonic()
            await serial_stream.close()
            with pytest.raises(TransportClosedError):
                await asyncio.wait_for(pending, TIMEOUT_S)
            serial_s = time.monotonic() - t0

        handled = asyncio.Event()

        async def silent(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            await reader.read()  # until the client closes
            writer.close()
            await writer.wait_closed()
            handled.set()

        server = await asyncio.start_server(silent, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        tcp_stream = TcpClientStream("127.0.0.1", port)
        await tcp_stream.open()
        pending = asyncio.ensure_future(tcp_stream.read())
        await asyncio.sleep(0.05)
        t0 = time.monotonic()
        await tcp_stream.close()
        with pytest.raises(TransportClosedError):
            await asyncio.wait_for(pending, TIMEOUT_S)
        tcp_s = time.monotonic() - t0
        await asyncio.wait_for(handled.wait(), TIMEOUT_S)
        server.close()
        await server.wait_closed()
        return serial_s, tcp_s

    serial_s, tcp_s = asyncio.run(scenario())
    assert serial_s < 0.5
    assert tcp_s < 0.5


def test_tcp_without_reconnect_ends_when_the_peer_closes() -> None:
    data = lines("$D", 50)

    async def scenario() -> tuple[bytes, bytes]:
        async with TcpServerEmulator(Capture.from_bytes(data), EmulatorOptions(rate=None)) as srv:
            assert isinstance(srv, TcpServerEmulator)
            stream = TcpClientStream("127.0.0.1", srv.port, TcpOptions(reconnect=None))
            await stream.open()
            await srv.run()
            got = await read_exactly(stream, len(data))
        end = await asyncio.wait_for(stream.read(), TIMEOUT_S)
        await stream.close()
        return got, end

    got, end = asyncio.run(scenario())
    assert got == data
    assert end == b""


def test_pty_emulator_whose_reader_was_killed_idles_and_serves_the_next_reader() -> None:
    # ``emulate --pty --repeat 0`` after its reader died: the master reports a hang-up, the
    # writer callback fired at once and the emulator spun at 90 % of a core (on main).
    line = b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
    # 200 reads a second of 480 bytes: the pty's buffer (about 20 kB) fills in 0.2 s.
    capture = Capture.from_timed((i * 5_000_000, line * 7) for i in range(100))

    async def scenario() -> tuple[float, int, bytes, bytes]:
        emu = PtyEmulator(capture, EmulatorOptions(rate=1.0, repeat=0), reader_settle_s=0.0)
        await emu.start()
        reader = os.open(emu.slave_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        play = asyncio.create_task(emu.run())
        await asyncio.sleep(0.3)
        first = os.read(reader, 65536)
        os.close(reader)  # the reader is killed
        await asyncio.sleep(0.3)  # the pty's buffer fills, then writes would fail
        cpu0, dropped0 = time.process_time(), emu.stats.dropped_chunks
        await asyncio.sleep(1.0)
        cpu = time.process_time() - cpu0
        dropped = emu.stats.dropped_chunks - dropped0
        again = os.open(emu.slave_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        await asyncio.sleep(0.3)
        second = os.read(again, 65536)
        os.close(again)
        play.cancel()
        await asyncio.gather(play, return_exceptions=True)
        await emu.close()
        return cpu, dropped, first, second

    cpu, dropped, first, second = asyncio.run(scenario())
    assert first.startswith(line)
    assert cpu < 0.15  # what pacing 200 chunks a second costs, not a spin (0.5-0.9 on main)
    assert 150 < dropped <= 220  # the chunks due in that second went nowhere
    assert line in second  # a new reader gets the stream again
