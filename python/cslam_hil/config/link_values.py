"""The fleet link's settings as a configuration gives them: its URL and its key file.

Read here (not in the link package) so that checking a configuration loads no link code;
the link uses the same functions when it opens.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["parse_udp_url", "read_key_file"]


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


def read_key_file(path: str | Path) -> bytes:
    """The 32-byte secret of a key file: 32 raw bytes, or 64 hexadecimal digits (one line).

    :class:`ValueError` saying what is wrong otherwise (missing, unreadable, wrong size).
    """
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read key file {path}: {exc.strerror}") from None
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
