"""``cslam-hil replay LOG.mcap [--config FILE] --out NEW.mcap``: exact re-run of a recording.

Feeds the raw sensor channels of LOG through the same decoders, with the recorded clocks,
into a new estimator and records the result to NEW. With the recorded configuration (the
default) the estimates are bit-identical to the live run; with --config the same data is
re-processed under other settings. A log cut short by a crash is recovered first.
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
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cslam_hil.config import ConfigError
    from cslam_hil.runtime.replay import replay

    try:
        result = replay(args.log, args.out, args.config)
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
