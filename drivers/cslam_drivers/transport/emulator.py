"""Emulators: replay a capture into a pseudo-terminal, a TCP server or UDP datagrams.

The driver under test opens the emulator's pty path as a serial port, connects to its TCP
port, or listens for its datagrams, exactly as it would the sensor: the same driver object
reads a real port or an emulated one. Chunks go out at their recorded offsets divided by
``rate`` (2.0 replays twice as fast), or back to back when ``rate`` is None.

Everything binds to 127.0.0.1 unless told otherwise; the emulators are for desks and tests.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import fcntl
import os
import select
import socket
import struct
import termios
import tty
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from cslam_drivers.transport.capture import Capture

__all__ = [
    "EmulatorOptions",
    "EmulatorStats",
    "PtyEmulator",
    "TcpServerEmulator",
    "UdpEmulator",
]


@dataclass(frozen=True, slots=True)
class EmulatorOptions:
    """How a capture is replayed."""

    rate: float | None = (
        1.0  # time scale: 1 recorded timing, 2 twice as fast; None as fast as possible
    )
    repeat: int = 1  # play the capture this many times (0: until stopped)
    drain_timeout_s: float = 5.0  # at the end, wait this long for the reader to take the bytes

    def validate(self) -> None:
        if self.rate is not None and not self.rate > 0.0:
            raise ValueError(f"rate must be > 0 or None (as fast as possible), got {self.rate}")
        if self.repeat < 0:
            raise ValueError(f"repeat must be >= 0, got {self.repeat}")
        if self.drain_timeout_s < 0.0:
            raise ValueError(f"drain_timeout_s must be >= 0, got {self.drain_timeout_s}")


@dataclass(slots=True)
class EmulatorStats:
    """What an emulator sent, and how late it was against the schedule."""

    chunks_sent: int = 0
    bytes_sent: int = 0
    passes: int = 0  # complete plays of the capture
    max_late_ns: int = 0  # worst delay of a chunk behind its scheduled time
    dropped_chunks: int = 0  # chunks due while no reader had the port open (not sent)


class _Emulator(abc.ABC):
    """Pacing shared by all emulators; subclasses deliver bytes."""

    def __init__(self, capture: Capture, options: EmulatorOptions | None) -> None:
        self.capture = capture
        self.options = options or EmulatorOptions()
        self.options.validate()
        self.stats = EmulatorStats()

    async def run(self) -> EmulatorStats:
        """Play the capture (``repeat`` times), then wait for the reader to drain it."""
        await self.start()
        await self.await_reader()
        loop = asyncio.get_running_loop()
        rate = self.options.rate
        passes = 0
        while self.options.repeat == 0 or passes < self.options.repeat:
            t0 = loop.time()
            for chunk in self.capture.chunks:
                if rate is not None:
                    due = t0 + chunk.offset_ns / 1e9 / rate
                    wait = due - loop.time()
                    if wait > 0:
                        await asyncio.sleep(wait)
                    else:
                        late_ns = int(-wait * 1e9)
                        self.stats.max_late_ns = max(self.stats.max_late_ns, late_ns)
                if self.reader_gone():
                    if rate is not None:
                        # A device talks on whether anyone listens: what falls due while
                        # nobody reads is lost, and the schedule goes on.
                        self.stats.dropped_chunks += 1
                        continue
                    await self.reader_back()  # as fast as the reader takes it: wait
                await self.send(chunk.data)
                self.stats.chunks_sent += 1
                self.stats.bytes_sent += len(chunk.data)
            passes += 1
            self.stats.passes = passes
        await self._drain()
        return self.stats

    @abc.abstractmethod
    async def start(self) -> None:
        """Create the pty or socket, so its path or port can be handed to the reader."""

    def reader_gone(self) -> bool:
        """True when no reader is there to take bytes (a pty nobody has open)."""
        return False

    async def reader_back(self) -> None:
        """Wait until a reader is there again (``reader_gone`` is False)."""
        await asyncio.sleep(0)

    async def await_reader(self) -> None:
        """Wait for whatever must exist before bytes flow (a TCP client).

        ``run`` calls it; a caller that paces delivery itself (the simulation rig) calls it
        once, then :meth:`send` chunk by chunk.
        """
        await asyncio.sleep(0)

    @abc.abstractmethod
    async def send(self, data: bytes) -> None:
        """Deliver ``data`` to the reader now (no pacing, not counted in ``stats``)."""

    async def _drain(self) -> None:
        """Wait until the reader took what was sent (bounded by ``drain_timeout_s``)."""
        await asyncio.sleep(0)

    @abc.abstractmethod
    async def close(self) -> None: ...

    async def __aenter__(self) -> _Emulator:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()


class PtyEmulator(_Emulator):
    """A pseudo-terminal whose slave side (``slave_path``) behaves like the sensor's port.

    With ``link_path`` a symlink to the slave is (re)created there, the way udev names a
    device; pointing it at a new emulator's pty emulates a device that was unplugged and
    plugged back. Opening a serial port flushes its input (pyserial does), so bytes sent
    before a reader has finished opening the port are lost, as on a real line: with
    ``wait_for_reader`` playing starts once a reader has the port open and has flushed its
    input (the master runs in packet mode, which reports the flush), or ``reader_settle_s``
    after it opened for readers that never flush.
    """

    def __init__(
        self,
        capture: Capture,
        options: EmulatorOptions | None = None,
        link_path: str | Path | None = None,
        *,
        wait_for_reader: bool = True,
        reader_timeout_s: float | None = 30.0,
        reader_settle_s: float = 1.0,
        drain_quiet_s: float = 0.25,
    ) -> None:
        super().__init__(capture, options)
        self.link_path = Path(link_path) if link_path is not None else None
        self.wait_for_reader = wait_for_reader
        self.reader_timeout_s = reader_timeout_s
        self.reader_settle_s = reader_settle_s
        # At the end the reader's queue must stay empty this long before the pty hangs up.
        self.drain_quiet_s = drain_quiet_s
        self._master: int | None = None
        self._poll = select.poll()
        self.slave_path = ""
        self.received = bytearray()  # what the reader wrote to the port (commands)

    @property
    def path(self) -> str:
        """The path a reader opens: the symlink when there is one, else the slave device."""
        return str(self.link_path) if self.link_path is not None else self.slave_path

    async def start(self) -> None:
        if self._master is not None:
            return
        master, slave = os.openpty()
        # Raw at once: in the default cooked mode the line discipline would turn CR into NL
        # and echo bytes back before the reader has set the port up.
        tty.setraw(slave, termios.TCSANOW)
        self.slave_path = os.ttyname(slave)
        # The emulator keeps only the master: a hang-up on it then tells whether a reader
        # has the slave open.
        os.close(slave)
        # Packet mode: reads of the master say when the reader flushes its input queue.
        fcntl.ioctl(master, termios.TIOCPKT, struct.pack("i", 1))
        os.set_blocking(master, False)
        self._master = master
        self._poll.register(master, select.POLLIN)
        if self.link_path is not None:
            tmp = self.link_path.with_name(self.link_path.name + ".tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(self.slave_path)
            tmp.replace(self.link_path)  # atomic re-point, as udev does

    def reader_attached(self) -> bool:
        """True while some process has the slave side open."""
        if self._master is None:
            return False
        return not any(ev & select.POLLHUP for _, ev in self._poll.poll(0))

    def reader_gone(self) -> bool:
        return not self.reader_attached()

    async def reader_back(self) -> None:
        loop = asyncio.get_running_loop()
        deadline = None if self.reader_timeout_s is None else loop.time() + self.reader_timeout_s
        while not self.reader_attached():
            if deadline is not None and loop.time() > deadline:
                raise TimeoutError(f"no reader opened {self.path}")
            await asyncio.sleep(0.005)

    async def await_reader(self) -> None:
        if not self.wait_for_reader:
            return
        await self.reader_back()
        loop = asyncio.get_running_loop()
        settle_until = loop.time() + self.reader_settle_s
        while not self._take_input() and loop.time() < settle_until:
            await asyncio.sleep(0.005)

    def _take_input(self) -> bool:
        """Read what the master has: data the reader wrote, and packet-mode status bytes.

        True when the reader flushed its input queue since the last call.
        """
        assert self._master is not None
        flushed = False
        with contextlib.suppress(OSError):  # EAGAIN: nothing; EIO: no reader
            while packet := os.read(self._master, 4097):
                if packet[0] == 0:  # TIOCPKT_DATA: bytes the reader wrote
                    self.received += packet[1:]
                elif packet[0] & termios.TIOCPKT_FLUSHREAD:
                    flushed = True
        return flushed

    async def send(self, data: bytes) -> None:
        assert self._master is not None
        self._take_input()
        view = memoryview(data)
        loop = asyncio.get_running_loop()
        while view:
            try:
                n = os.write(self._master, view)
                view = view[n:]
            except BlockingIOError:
                if not self.reader_attached():
                    # Nobody has the port open (the reader was killed): the rest is lost,
                    # as on a line nobody listens to. The master reports a hang-up, which
                    # would wake the writer callback below at once, again and again.
                    return
                # The terminal's buffer is full: the reader is slower than the replay.
                ready: asyncio.Future[None] = loop.create_future()

                def on_writable(fut: asyncio.Future[None] = ready) -> None:
                    if not fut.done():
                        fut.set_result(None)

                loop.add_writer(self._master, on_writable)
                try:
                    await asyncio.wait_for(ready, timeout=0.05)
                except TimeoutError:
                    pass
                finally:
                    loop.remove_writer(self._master)
                self._take_input()

    def pending_bytes(self) -> int | None:
        """Bytes written that the reader has not read yet (None when it cannot be told)."""
        try:
            fd = os.open(self.slave_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:  # an exclusive reader (TIOCEXCL) keeps others out
            return None
        try:
            buf = bytearray(4)
            fcntl.ioctl(fd, termios.FIONREAD, buf)
            return int.from_bytes(buf, "little")
        finally:
            os.close(fd)

    async def _drain(self) -> None:
        """Wait while a reader is attached and has bytes left to read.

        Bytes written to the master reach the reader's queue through the kernel's buffers
        with some delay, so an empty queue counts only once it stayed empty for a while.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.options.drain_timeout_s
        empty_since: float | None = None
        while loop.time() < deadline and self.reader_attached():
            pending = self.pending_bytes()
            now = loop.time()
            if pending == 0:
                empty_since = now if empty_since is None else empty_since
                if now - empty_since >= self.drain_quiet_s:
                    return
            else:
                empty_since = None
            await asyncio.sleep(0.01)

    async def close(self) -> None:
        """Hang up: a reader sees its port fail, as when a USB adapter is pulled."""
        master, self._master = self._master, None
        if master is not None:
            self._poll.unregister(master)
            os.close(master)


class TcpServerEmulator(_Emulator):
    """A TCP server on ``host:port`` (port 0: ephemeral, see ``port`` after ``start()``).

    Playing starts when the first client connects (within ``client_timeout_s``); every
    connected client gets the bytes from the moment it connected. At the end the
    connections are closed, which a reader sees as the sensor going away.
    """

    def __init__(
        self,
        capture: Capture,
        options: EmulatorOptions | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        client_timeout_s: float = 10.0,
    ) -> None:
        super().__init__(capture, options)
        self.host = host
        self.port = port
        self.client_timeout_s = client_timeout_s
        self.clients_served = 0
        self.received = bytearray()  # what clients sent (requests, logins)
        self._server: asyncio.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self._client_arrived: asyncio.Event | None = None

    async def start(self) -> None:
        if self._server is not None:
            return
        self._client_arrived = asyncio.Event()
        self._server = await asyncio.start_server(self._on_client, self.host, self.port)
        self.port = self._server.sockets[0].getsockname()[1]

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writers.add(writer)
        self.clients_served += 1
        assert self._client_arrived is not None
        self._client_arrived.set()
        try:
            while data := await reader.read(4096):
                self.received += data
        except OSError:
            pass
        finally:
            # The client hung up (or the server is closing): our side of the socket goes
            # too, or it would stay open until the server object is collected.
            self._writers.discard(writer)
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()

    async def await_reader(self) -> None:
        assert self._client_arrived is not None
        await asyncio.wait_for(self._client_arrived.wait(), timeout=self.client_timeout_s)

    async def send(self, data: bytes) -> None:
        for writer in list(self._writers):
            try:
                writer.write(data)
                await writer.drain()
            except OSError:
                self._writers.discard(writer)

    async def _drain(self) -> None:
        for writer in list(self._writers):
            with contextlib.suppress(OSError, asyncio.TimeoutError):
                await asyncio.wait_for(writer.drain(), timeout=self.options.drain_timeout_s)

    async def disconnect_clients(self) -> None:
        """Close every client connection (a sensor reboot), keeping the server listening."""
        for writer in list(self._writers):
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()
        self._writers.clear()

    async def close(self) -> None:
        await self.disconnect_clients()
        server, self._server = self._server, None
        if server is not None:
            server.close()
            await server.wait_closed()


class UdpEmulator(_Emulator):
    """Sends each chunk as one datagram to ``host:port``, as a UDP sensor does."""

    def __init__(
        self,
        capture: Capture,
        port: int,
        options: EmulatorOptions | None = None,
        host: str = "127.0.0.1",
    ) -> None:
        super().__init__(capture, options)
        if not 0 < port < 65536:
            raise ValueError(f"port must be in 1..65535, got {port}")
        self.host = host
        self.port = port
        self._sock: socket.socket | None = None

    async def start(self) -> None:
        if self._sock is None:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setblocking(False)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)

    async def send(self, data: bytes) -> None:
        assert self._sock is not None
        loop = asyncio.get_running_loop()
        await loop.sock_sendto(self._sock, data, (self.host, self.port))
        # As fast as possible still yields, so a reader in the same process keeps up.
        await asyncio.sleep(0)

    async def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
