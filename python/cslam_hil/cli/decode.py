"""``cslam-hil decode --format FMT SOURCE``: print decoded messages as JSON lines.

Like gpsd's ``gpsdecode``: one JSON object per message on stdout, with its ``type`` (the
message class) and every dataclass field (a fix has ``lat_deg``/``lon_deg``; enums print as
their values, arrays as lists, NaN and infinities as null), then a summary of frames,
errors and resyncs on stderr.

SOURCE is a capture file (see ``cslam_drivers.captures`` for how each format is read), a
serial device or pty (``/dev/ttyUSB0``, ``/dev/pts/7``), ``tcp://HOST:PORT`` or
``udp://[HOST]:PORT``. Live sources run until ``--duration`` ends, nothing arrived for
``--idle-timeout`` seconds, or the peer closes a TCP connection.

Messages from a file are stamped with the capture's own times: its recorded host times
(tlog, pcap, SICK JSON) or, for untimed byte logs, the time a serial line at ``--baud``
takes to deliver the bytes, counted from zero.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import enum
import json
import math
import stat
import sys
import time
from pathlib import Path
from typing import Any, TextIO
from urllib.parse import urlsplit

from cslam_drivers import formats
from cslam_drivers.captures import CaptureOptions, load_capture
from cslam_drivers.framing import StreamDecoder
from cslam_drivers.source import SensorSource
from cslam_drivers.transport import (
    ByteStream,
    ReconnectPolicy,
    SerialOptions,
    SerialStream,
    TcpClientStream,
    TcpOptions,
    UdpReceiver,
)
from cslam_hil.messages import Message, Stamp


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "decode",
        help="decode a capture file or live port into JSON lines",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--format", "-f", required=True, dest="fmt", help="protocol format")
    parser.add_argument("source", help="capture file, serial device, tcp://H:P or udp://[H]:P")
    parser.add_argument(
        "--baud", type=int, default=115200, help="serial baud rate (default 115200)"
    )
    parser.add_argument("--udp-port", type=int, default=None, help="pcap: only this UDP port")
    parser.add_argument("--duration", type=float, default=None, help="live: stop after S seconds")
    parser.add_argument(
        "--idle-timeout",
        type=float,
        default=None,
        help="live: stop after S seconds without bytes (default: 5 for ports, none for files)",
    )
    parser.add_argument("--no-stamps", action="store_true", help="omit host_mono_ns/host_utc_ns")
    parser.set_defaults(func=run)


class _HostClock:
    """The host clocks, for live decoding from the command line."""

    def now(self) -> Stamp:
        return Stamp(time.monotonic_ns(), time.time_ns())


def jsonable(value: Any) -> Any:
    """A JSON-ready copy of a message field value."""
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, (bytes, bytearray)):
        return bytes(value).hex()
    if isinstance(value, (tuple, list)):
        return [jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if tolist is not None:
        return jsonable(tolist())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return str(value)


def message_json(message: Message, stamps: bool = True) -> dict[str, Any]:
    """``{"type": class name, field: value, ...}`` for one message."""
    out: dict[str, Any] = {"type": type(message).__name__}
    for f in dataclasses.fields(message):
        if not stamps and f.name in ("host_mono_ns", "host_utc_ns"):
            continue
        out[f.name] = jsonable(getattr(message, f.name))
    return out


def _emit(messages: Any, out: TextIO, stamps: bool) -> int:
    n = 0
    for m in messages:
        out.write(json.dumps(message_json(m, stamps), separators=(",", ":")) + "\n")
        n += 1
    return n


def _summary(fmt: str, decoder: StreamDecoder, messages: int, extra: str = "") -> str:
    s = decoder.stats
    kinds = ", ".join(f"{k}={v}" for k, v in sorted(s.error_kinds.items()))
    text = (
        f"{fmt}: {messages} messages, {s.frames} frames, {s.errors} errors, {s.resyncs} resyncs, "
        f"{s.skipped_bytes} skipped bytes, {s.bytes_in} bytes"
    )
    if kinds:
        text += f" (errors: {kinds})"
    return text + extra


def _live_stream(source: str, baud: int) -> ByteStream | None:
    """The transport for a live SOURCE, or None when SOURCE is a regular file."""
    policy = ReconnectPolicy(initial_delay_s=0.05, max_delay_s=1.0)
    if "://" in source:
        url = urlsplit(source)
        if url.port is None:
            raise ValueError(f"{source}: a port is needed")
        if url.scheme == "tcp":
            return TcpClientStream(
                url.hostname or "127.0.0.1", url.port, TcpOptions(reconnect=policy)
            )
        if url.scheme == "udp":
            return UdpReceiver(url.hostname or "0.0.0.0", url.port)
        raise ValueError(f"{source}: unknown scheme {url.scheme!r} (tcp, udp)")
    path = Path(source)
    if path.exists() and stat.S_ISCHR(path.stat().st_mode):
        return SerialStream(source, SerialOptions(baudrate=baud, exclusive=False, reconnect=policy))
    return None


async def _decode_live(
    stream: ByteStream,
    decoder: StreamDecoder,
    args: argparse.Namespace,
    out: TextIO,
) -> int:
    source = SensorSource(args.fmt, stream, decoder, _HostClock())
    idle = args.idle_timeout if args.idle_timeout is not None else 5.0
    loop = asyncio.get_running_loop()
    deadline = None if args.duration is None else loop.time() + args.duration
    count = 0
    batches = source.batches()
    try:
        while True:
            timeout = idle
            if deadline is not None:
                timeout = min(timeout, deadline - loop.time())
                if timeout <= 0:
                    break
            try:
                batch = await asyncio.wait_for(batches.__anext__(), timeout=timeout)
            except (asyncio.TimeoutError, StopAsyncIteration):
                break
            count += _emit(batch.messages, out, not args.no_stamps)
            # A TCP peer that closed (end of an emulated capture) ends decoding.
            if isinstance(stream, TcpClientStream) and stream.stats.disconnects:
                break
    finally:
        await batches.aclose()
        await source.close()
    count += _emit(decoder.flush(_HostClock().now()), out, not args.no_stamps)
    h = source.health()
    print(
        _summary(
            args.fmt, decoder, count, f", {h.reconnects} reconnects, {h.disconnects} disconnects"
        ),
        file=sys.stderr,
    )
    return 0


def _decode_file(decoder: StreamDecoder, args: argparse.Namespace, out: TextIO) -> int:
    capture = load_capture(
        args.fmt, args.source, CaptureOptions(baud=args.baud, udp_port=args.udp_port)
    )
    start_utc = capture.start_utc_ns or 0
    count = 0
    stamp = Stamp(0, start_utc)
    for chunk in capture:
        stamp = Stamp(chunk.offset_ns, start_utc + chunk.offset_ns)
        count += _emit(decoder.feed(chunk.data, stamp), out, not args.no_stamps)
    count += _emit(decoder.flush(stamp), out, not args.no_stamps)
    print(_summary(args.fmt, decoder, count, f", {len(capture)} chunks"), file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    try:
        decoder = formats.decoder_for(args.fmt)
        stream = _live_stream(args.source, args.baud)
    except ValueError as exc:
        print(f"decode: {exc}", file=sys.stderr)
        return 2
    out = sys.stdout
    try:
        if stream is not None:
            return asyncio.run(_decode_live(stream, decoder, args, out))
        if not Path(args.source).is_file():
            print(f"decode: {args.source}: no such file", file=sys.stderr)
            return 2
        return _decode_file(decoder, args, out)
    except (OSError, ValueError) as exc:
        print(f"decode: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
