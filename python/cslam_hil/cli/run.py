"""``cslam-hil run --config boat.toml``: the onboard daemon.

Reads the configured sensors, orders their data in time, runs the boat's EKF-SLAM sub-map,
closes sub-maps by policy, records everything to MCAP, sends the estimate to the autopilot
and reports health. Stops cleanly (closing the MCAP with its index) on SIGINT or SIGTERM;
after SIGKILL or a power cut the file is still readable up to the last flush.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run the onboard daemon (sensors -> EKF-SLAM -> MCAP, MAVLink)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, help="boat configuration (TOML)")
    parser.add_argument("--mcap", help="recording path (default: outputs.mcap.directory)")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import asyncio  # here, not at the top: --help stays fast
    import signal

    from cslam_hil.config import ConfigError, link_key, load_config
    from cslam_hil.runtime.daemon import Daemon

    try:
        cfg = load_config(args.config)
        if cfg.link.enabled:
            link_key(cfg.link)  # the key file, before any port opens
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 1

    async def main() -> int:
        daemon = Daemon(cfg, mcap_path=args.mcap)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, daemon.stop)
        result = await daemon.run(args.duration)
        print(
            f"{cfg.display_name}: {result.events} events, {result.publishes} estimates"
            + (f", recorded to {result.mcap_path}" if result.mcap_path else ""),
            file=sys.stderr,
        )
        return 0

    return asyncio.run(main())
