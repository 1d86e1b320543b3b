"""Serial ports (and pseudo-terminals) through pyserial, reopened when they come back.

A USB serial adapter that is unplugged disappears from /dev and returns under the same name
(or a udev symlink) when plugged back; a pty whose master closes hangs up. Both show as a
read error or an empty read of a readable port; the stream then closes the port, reopens
the same path with backoff (so a symlink re-pointed at a new device is followed) and goes
on. The port is read non-blocking from the event loop (POSIX file descriptors).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from dataclasses import dataclass, field
from typing import Any

import serial

from cslam_drivers.transport.base import ByteStream, ReconnectPolicy, TransportClosedError

__all__ = ["SerialOptions", "SerialStream"]


@dataclass(frozen=True, slots=True)
class SerialOptions:
    """Line settings of a serial port (ignored by ptys, which have no line)."""

    baudrate: int = 115200  # bits per second
    bytesize: int = 8  # data bits: 5, 6, 7 or 8
    parity: str = "N"  # N, E, O, M or S
    stopbits: float = 1  # 1, 1.5 or 2
    rtscts: bool = False  # hardware flow control
    xonxoff: bool = False  # software flow control
    exclusive: bool = True  # lock the port (TIOCEXCL) so a second reader fails to open it
    max_read: int = 4096  # most bytes returned by one read()
    reconnect: ReconnectPolicy = field(default_factory=ReconnectPolicy)

    def validate(self) -> None:
        if self.baudrate <= 0:
            raise ValueError(f"baudrate must be > 0, got {self.baudrate}")
        if self.bytesize not in (5, 6, 7, 8):
            raise ValueError(f"bytesize must be 5, 6, 7 or 8, got {self.bytesize}")
        if self.parity not in ("N", "E", "O", "M", "S"):
            raise ValueError(f"parity must be one of N E O M S, got {self.parity!r}")
        if self.stopbits not in (1, 1.5, 2):
            raise ValueError(f"stopbits must be 1, 1.5 or 2, got {self.stopbits}")
        if self.max_read <= 0:
            raise ValueError(f"max_read must be > 0, got {self.max_read}")
        self.reconnect.validate()


def _read_now(fd: int, max_read: int) -> bytes:
    """One read of a port opened by pyserial: what it holds now, b"" if nothing.

    ``Serial.read`` with ``timeout=0`` is a select() and this read plus timeout
    bookkeeping, a visible cost at a hundred reads a second per port. Without the select
    an empty result is ambiguous (pyserial sets VMIN = VTIME = 0: a read of an idle port
    returns nothing, as does one of a hung-up port), so the caller asks again after the
    event loop said the port is readable, and only then is nothing a lost device.
    """
    try:
        return os.read(fd, max_read)
    except BlockingIOError:
        return b""


class SerialStream(ByteStream):
    """Bytes from a serial device path; survives the device disappearing and coming back."""

    def __init__(self, port: str, options: SerialOptions | None = None, name: str = "") -> None:
        super().__init__(name or f"serial:{port}")
        self.port = port
        self.options = options or SerialOptions()
        self.options.validate()
        self._serial: Any = None  # serial.Serial while open
        self._waiter: asyncio.Future[None] | None = None  # set while a read waits

    async def open(self) -> None:
        if self._serial is not None:
            return
        delay = self.options.reconnect.initial_delay_s
        while self._serial is None:
            self._check_open_allowed()
            try:
                self._serial = self._open_port()
            except (serial.SerialException, OSError, ValueError) as exc:
                self.stats.failed_opens += 1
                self.stats.last_error = str(exc)
                await self._sleep_unless_closed(delay)
                delay = self.options.reconnect.next_delay(delay)
        self.stats.connects += 1
        self.stats.connected = True

    def _open_port(self) -> Any:
        o = self.options
        port = serial.Serial(
            port=self.port,
            baudrate=o.baudrate,
            bytesize=o.bytesize,
            parity=o.parity,
            stopbits=o.stopbits,
            rtscts=o.rtscts,
            xonxoff=o.xonxoff,
            timeout=0,  # non-blocking: the event loop waits for readability
            exclusive=o.exclusive,
        )
        return port

    async def read(self) -> bytes:
        while True:
            if self._serial is None:
                await self.open()
            port = self._serial
            try:
                # Take what is there first; wait on the event loop only when nothing is.
                fd = port.fileno()
                data = _read_now(fd, self.options.max_read)
                if not data:
                    await self._wait_readable(fd)
                    data = _read_now(fd, self.options.max_read)
                    if not data:  # readable yet empty: device gone or pty hung up
                        raise serial.SerialException(
                            "device reports readiness to read but returned no data"
                        )
            except (serial.SerialException, OSError) as exc:
                if self._closed:
                    raise TransportClosedError(self.name) from exc
                self._drop(str(exc))
                continue
            if self._closed:
                raise TransportClosedError(self.name)
            if data:
                return self._count_in(data)

    async def _wait_readable(self, fd: int) -> None:
        loop = asyncio.get_running_loop()
        ready: asyncio.Future[None] = loop.create_future()

        def on_readable() -> None:
            if not ready.done():
                ready.set_result(None)

        self._waiter = ready
        loop.add_reader(fd, on_readable)
        try:
            await ready
        finally:
            loop.remove_reader(fd)
            self._waiter = None
        if self._closed:
            raise TransportClosedError(self.name)

    def _drop(self, reason: str) -> None:
        self._lost(reason)
        port, self._serial = self._serial, None
        if port is not None:
            # The device is already gone; nothing is left to release.
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    async def _release(self) -> None:
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)  # wake the waiting read, which sees the close
        port, self._serial = self._serial, None
        self.stats.connected = False
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()
