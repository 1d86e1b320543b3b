"""The work behind ``cslam-hil decode`` (see :mod:`cslam_hil.cli.decode`)."""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import stat
import sys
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
from cslam_drivers.transport.capture import Capture
from cslam_hil.cli.jsonl import message_json
from cslam_hil.messages import Stamp
from cslam_hil.runtime.clock import WallClock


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


def _live_stream(source: str, baud: int, reconnect: bool) -> ByteStream | None:
    """The transport for a live SOURCE, or None when SOURCE is a regular file."""
    policy = ReconnectPolicy(initial_delay_s=0.05, max_delay_s=1.0)
    if "://" in source:
        url = urlsplit(source)
        if url.port is None:
            raise ValueError(f"{source}: a port is needed")
        if url.scheme == "tcp":
            # Like netcat, the peer closing the connection ends decoding, unless asked to
            # reconnect (a sensor that reboots).
            options = TcpOptions(reconnect=policy if reconnect else None)
            return TcpClientStream(url.hostname or "127.0.0.1", url.port, options)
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
    source = SensorSource(args.fmt, stream, decoder, WallClock())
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
            except (TimeoutError, StopAsyncIteration):
                break
            count += _emit(batch.messages, out, not args.no_stamps)
    finally:
        await batches.aclose()
        await source.close()
    count += _emit(source.flush(), out, not args.no_stamps)
    h = source.health()
    print(
        _summary(
            args.fmt, decoder, count, f", {h.reconnects} reconnects, {h.disconnects} disconnects"
        ),
        file=sys.stderr,
    )
    return 0


def load_reported(command: str, args: argparse.Namespace, path: str) -> Capture:
    """The capture in ``path``, saying on stderr what its loader had to skip. ValueError
    when nothing of a non-empty file could be read (exit code 1, not an empty success)."""
    capture = load_capture(args.fmt, path, CaptureOptions(baud=args.baud, udp_port=args.udp_port))
    for part in capture.skipped:
        print(f"{command}: {path}: {part}", file=sys.stderr)
    if not capture.chunks and capture.skipped:
        raise ValueError(f"{path}: nothing readable as {args.fmt}")
    return capture


def _decode_file(decoder: StreamDecoder, args: argparse.Namespace, out: TextIO) -> int:
    capture = load_reported("decode", args, args.source)
    start_utc = capture.start_utc_ns or 0
    # The capture's own times stand for the clock; messages keep the decoder's empty sensor.
    source = SensorSource(args.fmt, None, decoder, None, label=False)
    count = 0
    stamp = Stamp(0, start_utc)
    for chunk in capture:
        stamp = Stamp(chunk.offset_ns, start_utc + chunk.offset_ns)
        count += _emit(source.decode(chunk.data, stamp), out, not args.no_stamps)
    count += _emit(source.flush(stamp), out, not args.no_stamps)
    print(_summary(args.fmt, decoder, count, f", {len(capture)} chunks"), file=sys.stderr)
    return 0


def run_decode(args: argparse.Namespace) -> int:
    try:
        options = formats.parse_options(args.fmt, args.decoder_option)
        decoder = formats.decoder_for(args.fmt, options)
        stream = _live_stream(args.source, args.baud, args.reconnect)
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
    except BrokenPipeError:
        # The reader (``| head``) went away: stop quietly, as gpsdecode does.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (OSError, ValueError) as exc:
        print(f"decode: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
