"""The work behind ``cslam-hil emulate`` (see :mod:`cslam_hil.cli.emulate`)."""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path

from cslam_drivers import formats
from cslam_drivers.transport import (
    EmulatorOptions,
    EmulatorStats,
    PtyEmulator,
    TcpServerEmulator,
    UdpEmulator,
)
from cslam_hil.cli._decoding import load_reported
from cslam_hil.cli.emulate import KNOWN_FORMATS


async def _run(args: argparse.Namespace) -> EmulatorStats:
    capture = load_reported("emulate", args, args.file)
    options = EmulatorOptions(rate=args.rate if args.rate > 0 else None, repeat=args.repeat)
    emulator: PtyEmulator | TcpServerEmulator | UdpEmulator
    if args.pty:
        emulator = PtyEmulator(capture, options, link_path=args.link)
        await emulator.start()
        where = f"pty {emulator.path}"
    elif args.tcp is not None:
        emulator = TcpServerEmulator(
            capture, options, host=args.host, port=args.tcp, client_timeout_s=args.client_timeout
        )
        await emulator.start()
        where = f"tcp {args.host}:{emulator.port}"
    else:
        emulator = UdpEmulator(capture, args.udp, options, host=args.host)
        await emulator.start()
        where = f"udp {args.host}:{args.udp}"
    print(where, flush=True)
    print(
        f"emulate: {args.fmt} {args.file}: {len(capture)} chunks, {capture.total_bytes} bytes, "
        f"{capture.duration_ns / 1e9:.3f} s {'recorded' if capture.timed else 'line-timed'}",
        file=sys.stderr,
        flush=True,
    )
    try:
        return await emulator.run()
    finally:
        await emulator.close()


def run_emulate(args: argparse.Namespace) -> int:
    if args.fmt not in KNOWN_FORMATS and args.fmt not in formats.DECODERS:
        known = ", ".join(sorted(KNOWN_FORMATS | set(formats.DECODERS)))
        print(f"emulate: unknown format {args.fmt!r} (known: {known})", file=sys.stderr)
        return 2
    if not Path(args.file).is_file():
        print(f"emulate: {args.file}: no such file", file=sys.stderr)
        return 2
    if args.rate < 0:
        print("emulate: --rate must be >= 0", file=sys.stderr)
        return 2
    try:
        stats = asyncio.run(_run(args))
    except TimeoutError:
        print("emulate: no client connected", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"emulate: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    print(
        f"emulate: sent {stats.chunks_sent} chunks, {stats.bytes_sent} bytes in {stats.passes} "
        f"passes, worst lateness {stats.max_late_ns / 1e6:.1f} ms, "
        f"{stats.dropped_chunks} chunks dropped while no reader had the port open",
        file=sys.stderr,
    )
    return 0
