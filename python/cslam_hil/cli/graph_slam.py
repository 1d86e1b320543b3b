"""``cslam-hil graph-slam LOG [LOG ...] --out DIR``: laser graph SLAM, after the fact.

Reads a CARMEN log (plain, .bz2 or .gz) or a cslam-hil daemon's MCAP log, builds the
keyframe graph (scan matching seeded by the odometry, loop closures verified geometrically),
optimizes it and writes into DIR: ``trajectory.tum`` (keyframes), ``trajectory_scans.tum``
(every scan, for ``cslam-hil eval relations``), ``graph.g2o``, ``map.png`` (occupancy grid),
``closures.csv`` and ``summary.json``. A progress bar shows on a terminal. ``--json`` prints
the summary. Exit codes: 0 done, 2 the log or the arguments are wrong.

Several logs, or one log cut by ``--split N`` into N sessions of equal duration, are
multi-session SLAM: each session's odometry is moved by a random rigid transform (seeded,
offsets up to ``--max-offset`` m, any yaw) so that no relative pose is known, sessions are
joined by verified inter-session closures, and DIR gets ``session_<i>/`` per session,
``component_<c>/`` per joined component (map coloured by session), ``inter_closures.csv``
and ``summary.json`` with the join events (docs/multi-session.md).
"""

from __future__ import annotations

import argparse
import math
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
    parser.add_argument(
        "log",
        nargs="+",
        help="CARMEN log (.clf, .log, .bz2, .gz) or daemon MCAP log; several: one session each",
    )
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
    parser.add_argument(
        "--split", type=int, default=1, metavar="N", help="cut each log into N sessions by time"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the sessions' random frames (default 0)"
    )
    parser.add_argument(
        "--max-offset",
        type=float,
        default=100.0,
        metavar="M",
        help="largest offset of a session's random frame, m (default 100; 0: frames kept)",
    )
    parser.add_argument(
        "--schedule",
        choices=("time", "sequence"),
        default="time",
        help="sessions advance together by time since their start (robots at once) or one "
        "after another (the same boat on different days); default time",
    )
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=run)


def _read(path: str, args: argparse.Namespace) -> LaserLog:
    from cslam_hil.graphslam.sources import open_laser_log, read_mcap_laser

    if args.sensor is not None:
        if args.format == "carmen":
            raise ValueError("--sensor applies to MCAP logs only")
        return read_mcap_laser(path, sensor=args.sensor)
    return open_laser_log(path, args.format)


def _report_issues(log: LaserLog) -> None:
    for issue in log.issues[:_SHOWN_ISSUES]:
        print(f"{log.source}:{issue.line_no}: {issue.message}", file=sys.stderr)
    if len(log.issues) > _SHOWN_ISSUES:
        print(f"... {len(log.issues) - _SHOWN_ISSUES} more skipped lines", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from cslam_hil.cli.progress import ProgressBar
    from cslam_hil.graphslam.outputs import GridOptions

    grid = GridOptions(resolution_m=args.resolution)
    logs = []
    try:
        grid.validate()
        if args.split < 1:
            raise ValueError(f"--split must be >= 1, got {args.split}")
        if not (args.max_offset >= 0.0 and math.isfinite(args.max_offset)):
            raise ValueError(f"--max-offset must be finite and >= 0, got {args.max_offset}")
        for path in args.log:
            log = _read(path, args)
            _report_issues(log)
            if not log.records:
                raise ValueError(f"{log.source}: no laser scans with odometry")
            logs.append(log)
        if len(logs) > 1 or args.split > 1:
            from cslam_hil.graphslam.multisession import move_log, random_frames, split_log

            sessions = [part for log in logs for part in split_log(log, args.split)]
            frames = random_frames(len(sessions), args.seed, args.max_offset)
            sessions = [move_log(s, f) for s, f in zip(sessions, frames, strict=True)]
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if len(logs) == 1 and args.split == 1:
        from cslam_hil.graphslam.pipeline import run_graph_slam

        bar = ProgressBar("graph-slam")
        try:
            result = run_graph_slam(logs[0], None, bar.update)
        finally:
            bar.close()
        return write_and_report(result, logs[0], Path(args.out), grid, as_json=args.json)
    return _run_sessions(sessions, args, grid)


def _run_sessions(sessions: list[LaserLog], args: argparse.Namespace, grid: Any) -> int:
    from cslam_hil.cli.progress import ProgressBar
    from cslam_hil.graphslam.multisession import MultiSessionOptions, run_multi_session
    from cslam_hil.graphslam.multisession_outputs import write_multi_session_outputs

    bar = ProgressBar("graph-slam")
    try:
        result = run_multi_session(
            sessions, MultiSessionOptions(schedule=args.schedule), bar.update
        )
    finally:
        bar.close()
    out = Path(args.out)
    doc = write_multi_session_outputs(out, result, grid)
    doc["seed"] = args.seed
    doc["max_offset_m"] = args.max_offset
    if args.json:
        from cslam_hil.cli.jsonl import report_json

        print(report_json({**doc, "out": str(out)}))
        return 0
    for s, sdoc in enumerate(doc["per_session"]):
        print(
            f"session {s}: {sdoc['records']} scans, {sdoc['keyframes']} keyframes, "
            f"{sdoc['closures_accepted']} closures within, component {sdoc['component']}"
        )
    for e in doc["joins"]:
        print(
            f"joined {e['groups'][0]} + {e['groups'][1]} at t={e['t_s']:.1f} s via sessions "
            f"{e['via_sessions']} ({e['closures']} closures)"
        )
    ic = doc["inter_closures"]
    print(
        f"inter-session closures: {ic['attempted']} verified, {ic['verified']} accepted, "
        f"{ic['believed']} believed; components {doc['components']}"
    )
    print(f"runtime {doc['runtime_s']:.1f} s; wrote {out}/")
    return 0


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
