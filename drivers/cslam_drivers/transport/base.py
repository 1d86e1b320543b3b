"""The byte-stream interface every transport implements, and its reconnect policy.

A transport hands out chunks of bytes as they arrive, in order, with arbitrary boundaries
(one byte, a datagram, whatever the kernel had). Live transports (serial, TCP) hide a lost
link: ``read()`` waits, reopens with backoff and goes on, counting the loss in ``stats``; only
``close()`` ends them. Finite transports (a file) return ``b""`` at the end.
"""

from __future__ import annotations

import abc
import asyncio
from dataclasses import dataclass
from types import TracebackType

__all__ = ["ByteStream", "ReconnectPolicy", "TransportClosedError", "TransportStats"]


class TransportClosedError(Exception):
    """``read()`` on a transport that was closed (or closed while it waited)."""


@dataclass(slots=True)
class TransportStats:
    """Counters of one transport; monotonically increasing except ``connected``."""

    bytes_in: int = 0
    chunks_in: int = 0  # reads that returned data (datagrams for UDP)
    connects: int = 0  # successful opens, the first one included
    disconnects: int = 0  # times an open link was lost (read error, EOF, hang-up)
    failed_opens: int = 0  # open attempts that failed (port absent, connection refused)
    dropped_chunks: int = 0  # chunks discarded because the reader fell behind (UDP queue)
    connected: bool = False
    last_error: str = ""  # text of the last error that cost the link

    @property
    def reconnects(self) -> int:
        """Opens after the first: how often the link came back."""
        return max(0, self.connects - 1)


@dataclass(frozen=True, slots=True)
class ReconnectPolicy:
    """How a live transport retries after it loses its link or fails to open.

    Delays grow geometrically from ``initial_delay_s`` by ``backoff`` up to ``max_delay_s``
    and restart from ``initial_delay_s`` after a successful open.
    """

    initial_delay_s: float = 0.05  # wait before the first retry
    max_delay_s: float = 2.0  # longest wait between two attempts
    backoff: float = 2.0  # factor applied to the wait after each failed attempt
    open_timeout_s: float = 5.0  # give up one connection attempt after this long

    def validate(self) -> None:
        if not self.initial_delay_s > 0.0:
            raise ValueError(f"initial_delay_s must be > 0, got {self.initial_delay_s}")
        if self.max_delay_s < self.initial_delay_s:
            raise ValueError(
                f"max_delay_s ({self.max_delay_s}) must be >= initial_delay_s "
                f"({self.initial_delay_s})"
            )
        if self.backoff < 1.0:
            raise ValueError(f"backoff must be >= 1, got {self.backoff}")
        if not self.open_timeout_s > 0.0:
            raise ValueError(f"open_timeout_s must be > 0, got {self.open_timeout_s}")

    def next_delay(self, delay_s: float) -> float:
        return min(self.max_delay_s, delay_s * self.backoff)


class ByteStream(abc.ABC):
    """A source of bytes: ``await read()`` returns the next chunk.

    Use as ``async with stream: ... await stream.read()``; ``open()`` is implied by the first
    ``read()``, and ``close()`` is idempotent and wakes a pending ``read()`` with
    :class:`TransportClosedError`.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.stats = TransportStats()
        self._closed = False
        self._close_event: asyncio.Event | None = None

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def finite(self) -> bool:
        """True when the stream ends by itself (``read()`` returns ``b""``), as a file does."""
        return False

    @abc.abstractmethod
    async def open(self) -> None:
        """Open the link, retrying live links until it works or the stream is closed."""

    @abc.abstractmethod
    async def read(self) -> bytes:
        """The next chunk (never empty for live links); ``b""`` only at the end of a finite one."""

    async def close(self) -> None:
        self._closed = True
        if self._close_event is not None:
            self._close_event.set()
        await self._release()

    @abc.abstractmethod
    async def _release(self) -> None:
        """Free the OS resources (port, socket); called by ``close()``."""

    def _closing(self) -> asyncio.Event:
        if self._close_event is None:
            self._close_event = asyncio.Event()
            if self._closed:
                self._close_event.set()
        return self._close_event

    async def _sleep_unless_closed(self, delay_s: float) -> None:
        """Sleep ``delay_s``; raise :class:`TransportClosedError` as soon as the stream closes."""
        try:
            await asyncio.wait_for(self._closing().wait(), timeout=delay_s)
        except TimeoutError:
            return
        raise TransportClosedError(self.name)

    def _check_open_allowed(self) -> None:
        if self._closed:
            raise TransportClosedError(self.name)

    def _count_in(self, data: bytes) -> bytes:
        self.stats.bytes_in += len(data)
        self.stats.chunks_in += 1
        return data

    def _lost(self, reason: str) -> None:
        self.stats.disconnects += 1
        self.stats.connected = False
        self.stats.last_error = reason

    async def __aenter__(self) -> ByteStream:
        await self.open()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()
