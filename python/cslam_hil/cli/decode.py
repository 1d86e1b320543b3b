"""``cslam-hil decode --format FMT SOURCE``: print decoded messages as JSON lines.

Like gpsd's ``gpsdecode``: one JSON object per message on stdout, with its ``type`` (the
message class) and every dataclass field (a fix has ``lat_deg``/``lon_deg``; enums print as
their values, arrays as lists, NaN and infinities as null), then a summary of frames,
errors and resyncs on stderr.

SOURCE is a capture file (see ``cslam_drivers.captures`` for how each format is read), a
serial device or pty (``/dev/ttyUSB0``, ``/dev/pts/7``), ``tcp://HOST:PORT`` or
``udp://[HOST]:PORT``. Live sources run until ``--duration`` ends, nothing arrived for
``--idle-timeout`` seconds, or the peer closes a TCP connection (unless ``--reconnect``).

Messages from a file are stamped with the capture's own times: its recorded host times
(tlog, pcap, SICK JSON) or, for untimed byte logs, the time a serial line at ``--baud``
takes to deliver the bytes, counted from zero.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "decode",
        help="decode a capture file or live port into JSON lines",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--format", "-f", required=True, dest="fmt", help="protocol format")
    parser.add_argument(
        "--decoder-option",
        "-o",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set up the decoder as the device is (the keys of a sensor's "
        "[sensors.NAME.decoder] table, e.g. output=rate for a KVH sending rates); repeatable",
    )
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
    parser.add_argument(
        "--reconnect", action="store_true", help="tcp: reconnect when the peer closes"
    )
    parser.add_argument("--no-stamps", action="store_true", help="omit host_mono_ns/host_utc_ns")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Imported here so that ``cslam-hil --help`` does not load every driver.
    from cslam_hil.cli._decoding import run_decode

    return run_decode(args)
