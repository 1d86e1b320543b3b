"""``cslam-hil replay LOG.mcap [--config FILE] --out NEW.mcap``: exact re-run of a recording.

Feeds the raw sensor channels of LOG through the same decoders, with the recorded clocks,
into a new estimator and records the result to NEW. With the recorded configuration (the
default) the estimates are bit-identical to the live run; with --config the same data is
re-processed under other settings. A log cut short by a crash is recovered first.

A boat that took part in CLSF fusions has the fusion node's sub-map closings and origin
updates in its log (``/link/in``); they are replayed too, unless --without-link: then the
boat's own data is re-run as a single boat (the demo's single-boat baseline).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "replay",
        help="re-run a recording's raw data through decoders and estimator",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("log", help="recorded MCAP")
    parser.add_argument("--config", help="configuration to use instead of the recorded one")
    parser.add_argument("--out", required=True, help="new MCAP to write")
    parser.add_argument(
        "--without-link",
        action="store_true",
        help="leave out the fleet link's events: re-run the boat as a single boat",
    )
    parser.add_argument(
        "--label", default="", help="label of the new log's estimates in analyses (e.g. single)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cslam_hil.config import ConfigError
    from cslam_hil.runtime.replay import replay

    try:
        result = replay(
            args.log,
            args.out,
            args.config,
            apply_link=not args.without_link,
            metadata={"label": args.label} if args.label else None,
        )
    except (ConfigError, ValueError) as exc:
        print(exc, file=sys.stderr)
        return 1
    s = result.core.stats
    note = "" if result.report.complete else f" (recovered: {result.report.error})"
    print(
        f"replayed {result.events} events{note}: {s.messages} messages, "
        f"{s.publishes} estimates, {s.submaps_closed} sub-maps closed -> {args.out}",
        file=sys.stderr,
    )
    return 0
