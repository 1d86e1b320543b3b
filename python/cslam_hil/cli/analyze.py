"""``cslam-hil analyze LOG.mcap [...] [--truth FILE | --gps-as-truth] --out DIR``.

Reads the logs (from ``demo``, ``run`` or ``replay``; truncated files are analysed up to
the cut), scores every boat's tracks against the reference, and writes ``metrics.json``,
``report.html`` with PNG figures (tracks with covariance ellipses and features, X/Y error
over time, covariance norm over time, CLSF vs single-boat EKF-SLAM, NEES), and the tracks
as TUM trajectories (``tum/``) and g2o pose graphs (``g2o/``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "analyze",
        help="post-analysis of MCAP logs: metrics.json, report.html, figures, TUM/g2o exports",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("logs", nargs="+", type=Path, help="MCAP logs (one per boat, or several)")
    ref = p.add_mutually_exclusive_group()
    ref.add_argument("--truth", type=Path, help="ground truth (cslam-hil-truth/1 JSON)")
    ref.add_argument("--gps-as-truth", action="store_true", help="use the logs' GNSS fixes")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--features",
        type=Path,
        default=None,
        help="true features from a truth document, with --gps-as-truth",
    )
    p.add_argument(
        "--from-s",
        type=float,
        default=None,
        help="score from this many seconds after the first estimate "
        "(default: when GPS was withheld, from the log's metadata)",
    )
    p.add_argument("--no-exports", action="store_true", help="skip TUM/g2o exports")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cslam_hil.analysis import analyze
    from cslam_hil.cli.progress import ProgressBar

    missing = [str(p) for p in args.logs if not p.is_file()]
    if missing:
        print(f"analyze: no such file: {', '.join(missing)}", file=sys.stderr)
        return 2
    bar = None if args.quiet else ProgressBar("reading logs")
    start_ns = None
    if args.from_s is not None:
        from cslam_hil.analysis.mcap_load import load_logs

        log = load_logs(args.logs)
        starts = [int(t.t_ns[0]) for t in log.tracks.values() if len(t)]
        start_ns = (min(starts) if starts else 0) + int(args.from_s * 1e9)
    try:
        result = analyze(
            args.logs,
            args.out,
            truth_file=args.truth,
            gps_as_truth=args.gps_as_truth,
            eval_start_ns=start_ns,
            progress=None if bar is None else bar.update,
            exports=not args.no_exports,
            features_file=args.features,
        )
    except ValueError as exc:
        print(f"analyze: {exc}", file=sys.stderr)
        return 2
    finally:
        if bar is not None:
            bar.close()
    m = result.metrics
    for t in m["truncated"]:
        print(f"warning: truncated log, analysed up to the cut: {t}", file=sys.stderr)
    from cslam_hil.cli.jsonl import report_json

    print(report_json({"vehicles": m["vehicles"], "fusions": m["fusions"]}))
    print(f"report: {result.report_path}")
    return 0
