"""``cslam-hil graph-slam LOG --out DIR``: laser graph SLAM of one session, after the fact.

Reads a CARMEN log (plain, .bz2 or .gz) or a cslam-hil daemon's MCAP log, builds the
keyframe graph (scan matching seeded by the odometry, loop closures verified geometrically),
optimizes it and writes into DIR: ``trajectory.tum`` (keyframes), ``trajectory_scans.tum``
(every scan, for ``cslam-hil eval relations``), ``graph.g2o``, ``map.png`` (occupancy grid),
``closures.csv`` and ``summary.json``. A progress bar shows on a terminal. ``--json`` prints
the summary. Exit codes: 0 done, 2 the log or the arguments are wrong.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # imported by run() only: --help stays free of numpy and the core
    from cslam_hil.graphslam.result import GraphSlamResult
    from cslam_hil.graphslam.sources import LaserLog

_SHOWN_ISSUES = 5


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "graph-slam",
        help="laser graph SLAM of a CARMEN or MCAP log: trajectory, graph, map, closures",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("log", help="CARMEN log (.clf, .log, .bz2, .gz) or daemon MCAP log")
    parser.add_argument(
        "--format",
        choices=("auto", "carmen", "mcap"),
        default="auto",
        help="log format (default: told by the file's first bytes)",
    )
    parser.add_argument("--out", required=True, help="output directory (created)")
    parser.add_argument("--sensor", help="MCAP: the laser to map when the log has several")
    parser.add_argument(
        "--resolution", type=float, default=0.05, help="map cell size in metres (default 0.05)"
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=run)


def _read(args: argparse.Namespace) -> LaserLog:
    from cslam_hil.graphslam.sources import open_laser_log, read_mcap_laser

    if args.sensor is not None:
        if args.format == "carmen":
            raise ValueError("--sensor applies to MCAP logs only")
        return read_mcap_laser(args.log, sensor=args.sensor)
    return open_laser_log(args.log, args.format)


def run(args: argparse.Namespace) -> int:
    from cslam_hil.cli.progress import ProgressBar
    from cslam_hil.graphslam.outputs import GridOptions

    grid = GridOptions(resolution_m=args.resolution)
    try:
        grid.validate()
        log = _read(args)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for issue in log.issues[:_SHOWN_ISSUES]:
        print(f"{log.source}:{issue.line_no}: {issue.message}", file=sys.stderr)
    if len(log.issues) > _SHOWN_ISSUES:
        print(f"... {len(log.issues) - _SHOWN_ISSUES} more skipped lines", file=sys.stderr)
    if not log.records:
        print(f"error: {log.source}: no laser scans with odometry", file=sys.stderr)
        return 2
    from cslam_hil.graphslam.pipeline import run_graph_slam

    bar = ProgressBar("graph-slam")
    try:
        result = run_graph_slam(log, None, bar.update)
    finally:
        bar.close()
    return write_and_report(result, log, Path(args.out), grid, as_json=args.json)


def write_and_report(
    result: GraphSlamResult, log: LaserLog, out: Path, grid: Any, *, as_json: bool
) -> int:
    """Write every output into ``out`` and print the summary (JSON or lines)."""
    from cslam_hil.graphslam.outputs import write_outputs

    paths, doc = write_outputs(out, result, log, grid)
    if as_json:
        from cslam_hil.cli.jsonl import report_json

        print(report_json({**doc, "out": str(out)}))
        return 0
    print(
        f"{log.source.name} ({log.format}): {doc['records']} scans over "
        f"{doc['log_duration_s']:.1f} s, {doc['line_issues']} "
        f"{'lines' if log.format == 'carmen' else 'messages'} skipped"
    )
    rejected = ", ".join(f"{n} {r}" for r, n in doc["closures_rejected_by_reason"].items())
    print(
        f"keyframes {doc['keyframes']}, loop closures {doc['closures_accepted']} accepted, "
        f"{doc['closures_rejected']} rejected" + (f" ({rejected})" if rejected else "")
    )
    rtf = doc["real_time_factor"]
    print(
        f"runtime {doc['runtime_s']:.1f} s, real-time factor "
        + ("inf" if rtf is None else f"{rtf:.1f}x")
    )
    print(f"wrote {out}/: {' '.join(p.name for p in paths.files().values())}")
    return 0
