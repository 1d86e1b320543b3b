"""``cslam-hil run --config boat.toml``: the onboard daemon.

Reads the configured sensors, orders their data in time, runs the boat's EKF-SLAM sub-map,
closes sub-maps by policy, records everything to MCAP, sends the estimate to the autopilot
and reports health. Stops cleanly (closing the MCAP with its index) on SIGINT or SIGTERM;
after SIGKILL or a power cut the file is still readable up to the last flush.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cslam_hil.config import BoatConfig
    from cslam_hil.messages import EstimateOut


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


class StderrStatus:
    """The daemon's status lines (health changes, a failed recording, a restarted task) on
    stderr, as the autopilot gets them in STATUSTEXT: an operator's terminal or journald."""

    def __init__(self, name: str) -> None:
        self.name = name

    def publish(self, estimate: EstimateOut) -> None:
        pass

    def status(self, severity: int, text: str, host_mono_ns: int) -> None:
        print(f"{self.name}: {text}", file=sys.stderr, flush=True)

    def tick(self, host_mono_ns: int, degraded: bool) -> None:
        pass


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

    for warning in missing_ports(cfg):
        print(f"{args.config}: warning: {warning}", file=sys.stderr, flush=True)

    async def main() -> int:
        try:
            daemon = Daemon(cfg, mcap_path=args.mcap, outputs=[StderrStatus(cfg.display_name)])
        except (OSError, ValueError) as exc:  # the autopilot's port, a signing state file
            print(f"{args.config}: cannot start: {exc}", file=sys.stderr)
            return 1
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


def missing_ports(cfg: BoatConfig) -> list[str]:
    """A line for every serial port or file of the configuration that does not exist now
    (the daemon keeps trying to open them: a USB adapter may come later, but an operator
    must see the name at start rather than only "never heard" in the health report)."""
    out = []
    for name, s in cfg.sensors.items():
        if s.transport in ("serial", "file") and not os.path.exists(s.port):
            out.append(
                f"sensors.{name}.port: {s.port} does not exist (sensor {name!r}, "
                f"{s.transport}; retrying while the daemon runs)"
            )
    return out
