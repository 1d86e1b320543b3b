"""Link settings as a configuration gives them: the fleet link's URL and key file, the
autopilot's MAVLink URL, and the bounded read of a small file they share.

Read here (not in the link package or the runtime) so that checking a configuration loads
no link code and says exactly what `run` will refuse; the link and the MAVLink output use
the same functions when they open.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = ["parse_mavlink_url", "parse_udp_url", "read_key_file", "read_small_file"]


def parse_udp_url(url: str) -> tuple[bool, str, int]:
    """``(listen, host, port)`` of a ``udpin:``/``udp:``/``udpout:`` connection string."""
    scheme, _, rest = url.partition(":")
    host, _, port_text = rest.rpartition(":")
    if scheme not in ("udp", "udpin", "udpout") or not host or not port_text.isdigit():
        raise ValueError(
            f"link url {url!r}: expected udpin:HOST:PORT, udp:HOST:PORT or udpout:HOST:PORT"
        )
    port = int(port_text)
    listen = scheme != "udpout"
    # Port 0 to listen on: any free port (tests, the desk rig; see UdpLink.local_port).
    if not (0 if listen else 1) <= port < 65536:
        raise ValueError(f"link url {url!r}: port must be in 1..65535")
    return listen, host, port


_KEY_FILE_MAX = 4096  # 64 hex digits with any line ending and comments would fit many times


def parse_mavlink_url(url: str) -> tuple[str, int] | str:
    """The autopilot output's ``udpout:HOST:PORT`` as ``(host, port)``, or a serial device
    path (``/dev/ttyACM0``) as is; :class:`ValueError` saying what is wrong otherwise."""
    if url.startswith("/"):
        return url
    scheme, _, rest = url.partition(":")
    host, _, port_text = rest.rpartition(":")
    if scheme != "udpout" or not host:
        raise ValueError(
            f"MAVLink url {url!r}: expected udpout:HOST:PORT or a serial device path (/dev/...)"
        )
    if not port_text.isdigit() or not 1 <= int(port_text) < 65536:
        raise ValueError(f"MAVLink url {url!r}: port must be in 1..65535")
    return host, int(port_text)


def read_small_file(path: str | Path, max_bytes: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``, read without blocking.

    A device (``/dev/zero`` would fill the memory), a FIFO (``open`` would wait for a
    writer forever), a directory or a larger file is refused with a :class:`ValueError`
    naming ``what`` and ``path``, as is a file that cannot be opened.
    """
    try:
        # O_NONBLOCK: opening a FIFO for reading returns at once instead of waiting for a
        # writer; fstat on the open descriptor then tells what it is (no race with a swap).
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise ValueError(f"cannot read {what} {path}: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what} {path} is not a regular file ({_file_kind(st.st_mode)})")
        if st.st_size > max_bytes:
            raise ValueError(f"{what} {path} is {st.st_size} bytes, more than {max_bytes}")
        try:
            raw = os.read(fd, max_bytes + 1)
        except OSError as exc:
            raise ValueError(f"cannot read {what} {path}: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(raw) > max_bytes:  # it grew since fstat
        raise ValueError(f"{what} {path} is more than {max_bytes} bytes")
    return raw


def read_key_file(path: str | Path) -> bytes:
    """The 32-byte secret of a key file: 32 raw bytes, or 64 hexadecimal digits (one line).

    Only a regular file of at most a few kilobytes is read (:func:`read_small_file`): a
    device, a FIFO or a directory is refused. :class:`ValueError` saying what is wrong
    otherwise (missing, unreadable, not a regular file, wrong size).
    """
    raw = read_small_file(path, _KEY_FILE_MAX, "key file")
    if len(raw) == 32:
        return raw
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ValueError(
        f"key file {path} must hold 32 raw bytes or 64 hexadecimal digits, got {len(raw)} bytes"
    )


def _file_kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"
