"""``cslam-hil emulate --format FMT FILE --pty|--tcp PORT|--udp PORT [--rate X]``.

Replays a capture the way the sensor sent it: into a pseudo-terminal (a driver opens its
path as a serial port), from a TCP server on 127.0.0.1:PORT (playing starts when the first
client connects) or as UDP datagrams to 127.0.0.1:PORT. Chunks keep their recorded timing
scaled by ``--rate`` (2 = twice as fast; 0 = as fast as possible); untimed byte logs are
timed as a serial line at ``--baud`` delivers them.

A pty whose reader goes away (killed, or closed the port) is treated as a line nobody
listens to: with a rate, what falls due meanwhile is dropped (counted in the summary) and
the schedule goes on, so the next reader to open the port gets the stream where it is; at
``--rate 0`` playing waits for a reader to come back.

The first line on stdout says where to connect (``pty /dev/pts/7``, ``tcp 127.0.0.1:4001``,
``udp 127.0.0.1:2368``); a summary goes to stderr at the end.
"""

from __future__ import annotations

import argparse
from typing import Any

# Formats the issue names; accepted even while a decoder is not registered, since replaying
# needs none.
KNOWN_FORMATS = frozenset(
    {"nmea", "pd0", "pd6", "waterlinked", "kvh", "cola-a", "cola-b", "velodyne", "tlog", "mavlink"}
)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "emulate",
        help="replay a capture into a pty, a TCP server or UDP datagrams",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--format", "-f", required=True, dest="fmt", help="protocol format")
    parser.add_argument("file", help="capture file")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="into a pseudo-terminal")
    where.add_argument("--tcp", type=int, metavar="PORT", help="TCP server port (0: any)")
    where.add_argument("--udp", type=int, metavar="PORT", help="UDP destination port")
    parser.add_argument("--host", default="127.0.0.1", help="address to serve or send to")
    parser.add_argument(
        "--rate", type=float, default=1.0, help="time scale; 0 = as fast as possible"
    )
    parser.add_argument("--repeat", type=int, default=1, help="plays (0: until interrupted)")
    parser.add_argument("--baud", type=int, default=115200, help="line rate timing untimed logs")
    parser.add_argument("--link", default=None, help="pty: also make a symlink at this path")
    parser.add_argument("--udp-port", type=int, default=None, help="pcap: only this UDP port")
    parser.add_argument(
        "--client-timeout", type=float, default=60.0, help="tcp: wait this long for a client"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Imported here so that ``cslam-hil --help`` does not load every driver.
    from cslam_hil.cli._emulating import run_emulate

    return run_emulate(args)
