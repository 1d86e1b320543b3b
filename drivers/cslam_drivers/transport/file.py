"""A recorded file read as a byte stream, so a source reads a log the way it reads a port."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import BinaryIO

from cslam_drivers.transport.base import ByteStream, TransportClosedError

__all__ = ["FileStream"]


class FileStream(ByteStream):
    """The bytes of ``path`` in chunks of ``chunk_size``; ``b""`` at the end of the file."""

    def __init__(self, path: str | Path, chunk_size: int = 65536, name: str = "") -> None:
        super().__init__(name or f"file:{path}")
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0, got {chunk_size}")
        self.path = Path(path)
        self.chunk_size = chunk_size
        self._file: BinaryIO | None = None
        self._eof = False

    @property
    def finite(self) -> bool:
        return True

    async def open(self) -> None:
        if self._file is not None or self._eof:
            return
        self._check_open_allowed()
        self._file = self.path.open("rb")
        self.stats.connects += 1
        self.stats.connected = True

    async def read(self) -> bytes:
        if self._closed:
            raise TransportClosedError(self.name)
        await self.open()
        if self._file is None:
            return b""
        data = self._file.read(self.chunk_size)
        await asyncio.sleep(0)  # let other tasks run between chunks of a large file
        if not data:
            self._eof = True
            await self._release()
            return b""
        return self._count_in(data)

    async def _release(self) -> None:
        file, self._file = self._file, None
        self.stats.connected = False
        if file is not None:
            file.close()
