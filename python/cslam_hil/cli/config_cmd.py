"""``cslam-hil config check FILE`` and ``cslam-hil config dump [FILE]``.

``check`` loads a boat configuration and prints every error with its key path and the
allowed values (exit 1), or a one-line summary of the boat (exit 0). ``dump`` prints a
configuration with every field, default or not, and its comment: without FILE the defaults
of every section (with one example sensor), with FILE that file as the daemon would see it.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "config",
        help="check or dump a boat configuration (TOML)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="report every error of FILE")
    check.add_argument("file")
    check.set_defaults(func=run_check)
    dump = sub.add_parser("dump", help="print every field (defaults, or FILE as loaded)")
    dump.add_argument("file", nargs="?")
    dump.set_defaults(func=run_dump)


def run_check(args: argparse.Namespace) -> int:
    from cslam_hil.config import ConfigError, link_key, load_config

    try:
        cfg = load_config(args.file)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 1
    if cfg.link.enabled:
        # The key lives on the boat, not necessarily where a file is checked: a warning
        # here, an error when `cslam-hil run` starts.
        try:
            link_key(cfg.link)
        except ConfigError as exc:
            issues = "; ".join(str(i) for i in exc.issues)
            print(f"{args.file}: warning: {issues} (cslam-hil run will refuse)", file=sys.stderr)
    sensors = ", ".join(
        f"{n} ({s.role}: {s.format} over {s.transport})" for n, s in cfg.sensors.items()
    )
    who = f"vehicle {cfg.vehicle_id} {cfg.display_name}"
    link = (
        f"; link to system {cfg.link.node_system_id} on {cfg.link.url}"
        + (" (signed)" if cfg.link.key_file else " (unsigned)")
        if cfg.link.enabled
        else ""
    )
    m, lv = cfg.outputs.mavlink, cfg.outputs.live
    autopilot = f"; autopilot: {m.mode} on {m.url}" if m.enabled else ""
    live = f"; live view on ws://{lv.host}:{lv.port}" if lv.enabled else ""
    print(f"{args.file}: OK: {who}; sensors: {sensors or 'none'}{link}{autopilot}{live}")
    return 0


def run_dump(args: argparse.Namespace) -> int:
    from cslam_hil.config import BoatConfig, ConfigError, SensorConfig, dump_toml, load_config

    if args.file:
        try:
            cfg = load_config(args.file)
        except ConfigError as exc:
            print(exc, file=sys.stderr)
            return 1
    else:
        cfg = BoatConfig(
            vehicle_id=1,
            sensors={"example": SensorConfig(role="gps", format="nmea", port="/dev/ttyUSB0")},
        )
    sys.stdout.write(dump_toml(cfg))
    return 0
