"""``cslam-hil mcap recover IN OUT``: a crashed or damaged recording made whole again.

A daemon killed by SIGKILL or a power cut leaves an MCAP file without its summary: this
package's readers and ``mcap``'s stream reader read it, but indexed readers (the ``mcap``
package's ``make_reader``, viewers that seek) see nothing. ``recover`` writes every
readable message to OUT with a fresh index and summary, skipping damaged chunks, and
prints what it skipped. Exit codes: 0 written (even with parts skipped), 2 IN cannot be
read or OUT cannot be written.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "mcap",
        help="MCAP file tools (recover a crashed or damaged recording)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="mcap_command", metavar="ACTION", required=True)
    recover = sub.add_parser("recover", help="rewrite IN as a complete, indexed OUT")
    recover.add_argument("input", metavar="IN")
    recover.add_argument("output", metavar="OUT")
    recover.set_defaults(func=run_recover)


def run_recover(args: argparse.Namespace) -> int:
    from cslam_hil.recording.recover import recover_mcap

    try:
        r = recover_mcap(args.input, args.output)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    s = r.salvage
    for skipped in s.skipped:
        print(f"{args.input}: skipped {skipped}", file=sys.stderr)
    if r.unknown_channel_messages:
        print(
            f"{args.input}: left out {r.unknown_channel_messages} messages whose channel "
            "was defined in a lost chunk",
            file=sys.stderr,
        )
    print(
        f"{args.output}: {r.messages} messages on {r.channels} channels, {r.metadata} "
        f"metadata records ({s.chunks_read} chunks read, {s.chunks_skipped} damaged)"
    )
    return 0
