"""Entry point of the ``cslam-hil`` command.

Each subcommand lives in its own module under ``cslam_hil.cli`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable taking the
parsed namespace and returning the exit code. Modules are imported lazily by name so that
``cslam-hil --help`` stays fast and a broken optional dependency only breaks its command.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# Subcommand modules, in the order --help lists them.
SUBCOMMAND_MODULES: tuple[str, ...] = (
    "cslam_hil.cli.doctor",
    "cslam_hil.cli.config_cmd",
    "cslam_hil.cli.run",
    "cslam_hil.cli.fusion_node",
    "cslam_hil.cli.replay",
    "cslam_hil.cli.decode",
    "cslam_hil.cli.emulate",
    "cslam_hil.cli.eval",
    "cslam_hil.cli.pgo",
    "cslam_hil.cli.graph_slam",
    "cslam_hil.cli.demo",
    "cslam_hil.cli.analyze",
    "cslam_hil.cli.mcap_cmd",
)


class _VersionAction(argparse.Action):
    """--version, reading the installed version only when asked (importlib.metadata is slow
    to import)."""

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        from cslam_hil import __version__

        print(f"cslam-hil {__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cslam-hil",
        description="Collaborative SLAM runtime for autonomous surface craft.",
    )
    parser.add_argument("--version", action=_VersionAction, nargs=0, help="print the version")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in SUBCOMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    code: int = args.func(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
