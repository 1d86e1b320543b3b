"""UDP receiver: one datagram per read (Velodyne packets, MAVLink over UDP, NMEA over UDP).

Datagram boundaries are kept, which packet protocols rely on. UDP has no connection to
lose; a reader that falls behind loses the oldest datagrams, counted in
``stats.dropped_chunks``, rather than letting the queue grow without bound.
"""

from __future__ import annotations

import asyncio
import collections
import socket
from dataclasses import dataclass

from cslam_drivers.transport.base import ByteStream, TransportClosedError

__all__ = ["UdpOptions", "UdpReceiver"]


@dataclass(frozen=True, slots=True)
class UdpOptions:
    """Options of a UDP receiver."""

    queue_datagrams: int = 4096  # datagrams held for a slow reader before the oldest go
    receive_buffer_bytes: int | None = 4 * 1024 * 1024  # SO_RCVBUF request; None: OS default
    reuse_port: bool = False  # SO_REUSEPORT, so several processes can listen (broadcasts)
    multicast_group: str | None = None  # join this IPv4 group on all interfaces

    def validate(self) -> None:
        if self.queue_datagrams <= 0:
            raise ValueError(f"queue_datagrams must be > 0, got {self.queue_datagrams}")
        if self.receive_buffer_bytes is not None and self.receive_buffer_bytes <= 0:
            raise ValueError("receive_buffer_bytes must be > 0 or None")


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpReceiver) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        self.owner._received(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.owner.stats.last_error = str(exc)


class UdpReceiver(ByteStream):
    """Datagrams arriving at ``host:port`` (port 0: an ephemeral port, see ``local_port``)."""

    def __init__(
        self,
        host: str = "0.0.0.0",
        port: int = 0,
        options: UdpOptions | None = None,
        name: str = "",
    ) -> None:
        super().__init__(name or f"udp:{host}:{port}")
        if not 0 <= port < 65536:
            raise ValueError(f"port must be in 0..65535, got {port}")
        self.host = host
        self.port = port
        self.options = options or UdpOptions()
        self.options.validate()
        self.last_peer: tuple[str | object, ...] | None = None  # sender of the last datagram
        self._transport: asyncio.DatagramTransport | None = None
        self._queue: collections.deque[bytes] = collections.deque()
        self._arrived: asyncio.Event | None = None

    @property
    def local_port(self) -> int:
        """The bound port (the chosen one when constructed with port 0); needs ``open()``."""
        if self._transport is None:
            raise RuntimeError(f"{self.name}: not open")
        port: int = self._transport.get_extra_info("sockname")[1]
        return port

    async def open(self) -> None:
        if self._transport is not None:
            return
        self._check_open_allowed()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if self.options.reuse_port:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            if self.options.receive_buffer_bytes is not None:
                sock.setsockopt(
                    socket.SOL_SOCKET, socket.SO_RCVBUF, self.options.receive_buffer_bytes
                )
            sock.bind((self.host, self.port))
            if self.options.multicast_group is not None:
                membership = socket.inet_aton(self.options.multicast_group) + socket.inet_aton(
                    "0.0.0.0"
                )
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
        except OSError:
            sock.close()
            raise
        loop = asyncio.get_running_loop()
        self._arrived = asyncio.Event()
        transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self), sock=sock)
        self._transport = transport
        self.stats.connects += 1
        self.stats.connected = True

    def _received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        if len(self._queue) >= self.options.queue_datagrams:
            self._queue.popleft()
            self.stats.dropped_chunks += 1
        self._queue.append(data)
        self.last_peer = addr
        if self._arrived is not None:
            self._arrived.set()

    async def read(self) -> bytes:
        await self.open()
        assert self._arrived is not None
        while not self._queue:
            if self._closed:
                raise TransportClosedError(self.name)
            self._arrived.clear()
            waiting = asyncio.ensure_future(self._arrived.wait())
            closing = asyncio.ensure_future(self._closing().wait())
            try:
                await asyncio.wait({waiting, closing}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                waiting.cancel()
                closing.cancel()
        return self._count_in(self._queue.popleft())

    async def _release(self) -> None:
        transport, self._transport = self._transport, None
        self.stats.connected = False
        if transport is not None:
            transport.close()
