"""A gpsd client: a TCP stream to gpsd (port 2947) that asks for its JSON reports.

gpsd sends nothing until a client WATCHes, so the stream sends the WATCH after every
(re)connect, before the first read; what arrives is gpsd's JSON, one report a line, for the
``gpsd_json`` decoder. A gpsd that restarts is reconnected to (and WATCHed again) like any
TCP sensor. This is the whole client: the protocol's other commands (POLL, DEVICE) are not
needed to read a receiver, so no gpsd client library is taken on for them.
"""

from __future__ import annotations

from cslam_drivers.gps.gpsd_json import GPSD_PORT, watch_command
from cslam_drivers.transport.tcp import TcpClientStream, TcpOptions

__all__ = ["GPSD_PORT", "GpsdStream"]


class GpsdStream(TcpClientStream):
    """gpsd's reports from ``host:port``; ``device``: the one receiver to watch (empty:
    every device gpsd has)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = GPSD_PORT,
        device: str = "",
        options: TcpOptions | None = None,
        name: str = "",
    ) -> None:
        super().__init__(host, port, options, name=name or f"gpsd:{host}:{port}")
        self.device = device
        self._watching = False

    async def open(self) -> None:
        was_open = self._reader is not None
        await super().open()
        if not was_open or not self._watching:
            try:
                await self.write(watch_command(self.device))
                self._watching = True
            except OSError as exc:
                # The next read sees the dead connection and reconnects, WATCHing again.
                self.stats.last_error = str(exc) or type(exc).__name__

    async def _disconnect(self) -> None:
        self._watching = False
        await super()._disconnect()
