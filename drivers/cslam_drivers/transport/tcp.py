"""TCP client stream that reconnects: a sensor's TCP port (SICK 2111/2112, Water Linked 16171).

A sensor that reboots, or a network that drops, closes or resets the connection; the stream
reconnects with backoff and goes on. Bytes in flight when the link died are lost, as on the
real link; the loss shows in ``stats.disconnects``.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass, field

from cslam_drivers.transport.base import ByteStream, ReconnectPolicy, TransportClosedError

__all__ = ["TcpClientStream", "TcpOptions"]


@dataclass(frozen=True, slots=True)
class TcpOptions:
    """Options of a TCP client stream."""

    max_read: int = 65536  # most bytes returned by one read()
    idle_timeout_s: float | None = None  # reconnect when nothing arrived for this long
    # None: no retries; the stream ends (read() returns b"") when the peer closes, as netcat.
    reconnect: ReconnectPolicy | None = field(default_factory=ReconnectPolicy)

    def validate(self) -> None:
        if self.max_read <= 0:
            raise ValueError(f"max_read must be > 0, got {self.max_read}")
        if self.idle_timeout_s is not None and not self.idle_timeout_s > 0.0:
            raise ValueError(f"idle_timeout_s must be > 0 or None, got {self.idle_timeout_s}")
        if self.reconnect is not None:
            self.reconnect.validate()


class TcpClientStream(ByteStream):
    """Bytes received from ``host:port``; the connection is re-established when lost."""

    def __init__(
        self, host: str, port: int, options: TcpOptions | None = None, name: str = ""
    ) -> None:
        super().__init__(name or f"tcp:{host}:{port}")
        if not 0 < port < 65536:
            raise ValueError(f"port must be in 1..65535, got {port}")
        self.host = host
        self.port = port
        self.options = options or TcpOptions()
        self.options.validate()
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._ended = False  # without reconnect: the peer closed and the stream is over

    @property
    def finite(self) -> bool:
        return self.options.reconnect is None

    async def open(self) -> None:
        if self._reader is not None:
            return
        policy = self.options.reconnect
        delay = policy.initial_delay_s if policy is not None else 0.0
        while self._reader is None:
            self._check_open_allowed()
            try:
                self._reader, self._writer = await asyncio.wait_for(
                    asyncio.open_connection(self.host, self.port),
                    timeout=policy.open_timeout_s if policy is not None else None,
                )
            except (TimeoutError, OSError) as exc:
                self.stats.failed_opens += 1
                self.stats.last_error = str(exc) or type(exc).__name__
                if policy is None:
                    raise OSError(f"{self.name}: {self.stats.last_error}") from exc
                await self._sleep_unless_closed(delay)
                delay = policy.next_delay(delay)
        self.stats.connects += 1
        self.stats.connected = True

    async def write(self, data: bytes) -> None:
        """Send bytes to the sensor (commands, logins); raises OSError when not connected."""
        if self._writer is None:
            raise OSError(f"{self.name}: not connected")
        self._writer.write(data)
        await self._writer.drain()

    async def read(self) -> bytes:
        while True:
            if self._ended:
                return b""
            if self._reader is None:
                await self.open()
            assert self._reader is not None
            try:
                # close() closes the connection, which ends a pending read with EOF.
                data = await asyncio.wait_for(
                    self._reader.read(self.options.max_read), timeout=self.options.idle_timeout_s
                )
            except TimeoutError:
                await self._drop("idle timeout")
                continue
            except OSError as exc:
                if self._closed:
                    raise TransportClosedError(self.name) from exc
                await self._drop(str(exc) or type(exc).__name__)
                continue
            if self._closed:
                raise TransportClosedError(self.name)
            if not data:
                await self._drop("connection closed by peer")
                continue
            return self._count_in(data)

    async def _drop(self, reason: str) -> None:
        self._lost(reason)
        await self._disconnect()
        if self.options.reconnect is None:
            self._ended = True

    async def _disconnect(self) -> None:
        writer, self._writer, self._reader = self._writer, None, None
        if writer is not None:
            writer.close()
            # A reset connection has nothing left to flush.
            with contextlib.suppress(OSError):
                await writer.wait_closed()

    async def _release(self) -> None:
        self.stats.connected = False
        await self._disconnect()
