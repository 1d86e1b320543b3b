"""``cslam-hil pgo FILE [FILE ...]``: optimize a g2o or TORO pose graph and report the result.

Reads the file (SE(2) or SE(3), with or without VERTEX lines; g2o, TORO 2D/3D, or
GTSAM's 2D dialect whose EDGE2 entries are covariances, told apart by their content),
optionally puts a robust kernel on the loop closures or runs the outlier mechanism, solves
with Levenberg-Marquardt
(Ceres, CHOLMOD) and prints the errors before and after. ``--json`` prints one JSON
object with ``nodes``, ``edges``, ``initial_error``, ``final_error``, ``iterations``,
``solve_seconds`` and ``termination`` among others; a number that is not finite (an error
that overflowed) is ``null``, so the output is always strict JSON. Exit codes: 0 solved,
1 the solver failed, 2 the file or the arguments are wrong.

Several files are read as sessions of one graph (one robot's or one day's file each, node
ids unique across them, e.g. GTSAM Symbol keys): an edge an earlier file already has (an
inter-robot closure written in both robots' files) is dropped, and the merged graph is
solved; ``--json`` then adds ``sessions`` (per file: vertices, edges, inter-session and
duplicate edges), ``duplicate_edges``, ``conflicting_edges`` and ``components``. Sessions
that no edge links stay apart, each anchored at its lowest id.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cslam_hil.core.pose_graph import MergedGraph

_KERNELS = ("huber", "cauchy", "dcs")
_FORMATS = {"auto": 0, "g2o": 1, "toro": 2, "gtsam": 3}
_INITS = {"file": 0, "odometry": 1, "spanning-tree": 2}


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "pgo",
        help="optimize a g2o/TORO pose graph (Levenberg-Marquardt on Ceres)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "files",
        nargs="+",
        metavar="FILE",
        help="g2o, TORO (2D or 3D) or GTSAM pose-graph file; several: merged as sessions",
    )
    parser.add_argument("--out", help="write the optimized graph here (.g2o, or .graph for TORO)")
    parser.add_argument(
        "--format",
        choices=sorted(_FORMATS),
        default="auto",
        help="file dialect (gtsam: EDGE2 entries are covariances, as in GTSAM's examples)",
    )
    parser.add_argument(
        "--robust",
        metavar="KERNEL:WIDTH",
        help="robust kernel on every loop closure: huber:W, cauchy:W (W in whitened residual "
        "units) or dcs:PHI",
    )
    parser.add_argument(
        "--reject-outliers",
        action="store_true",
        help="outlier mechanism: DCS solve, switch off inconsistent loop closures, re-solve",
    )
    parser.add_argument("--init", choices=sorted(_INITS), default="file", help="initial guess")
    parser.add_argument(
        "--repair-information",
        action="store_true",
        help="replace information matrices that are not positive definite (cubicle.g2o has "
        "indefinite ones) by the nearest positive-definite ones instead of failing",
    )
    parser.add_argument("--max-iterations", type=int, default=100, help="LM iterations")
    parser.add_argument(
        "--tolerance", type=float, default=1e-6, help="stop at this relative cost decrease"
    )
    parser.add_argument("--threads", type=int, default=1, help="solver threads")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def _parse_robust(text: str) -> tuple[str, float]:
    kernel, sep, width_text = text.partition(":")
    kernel = kernel.lower()
    if kernel not in _KERNELS or not sep:
        raise ValueError(f"--robust must be KERNEL:WIDTH with KERNEL in {_KERNELS}, got {text!r}")
    try:
        width = float(width_text)
    except ValueError:
        raise ValueError(f"--robust width must be a number, got {width_text!r}") from None
    if not width > 0.0:
        raise ValueError(f"--robust width must be > 0, got {width}")
    return kernel, width


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from cslam_hil.core import pose_graph as pg

    try:
        robust = _parse_robust(args.robust) if args.robust else None
        options = pg.PoseGraphOptions(
            max_iterations=args.max_iterations,
            function_tolerance=args.tolerance,
            num_threads=args.threads,
            outliers=pg.OutlierOptions(enabled=args.reject_outliers),
        )
        options.to_core()  # validates
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    t0 = time.perf_counter()
    dialect, init = pg.GraphFormat(_FORMATS[args.format]), pg.InitMode(_INITS[args.init])
    merged: pg.MergedGraph | None = None
    try:
        if len(args.files) == 1:
            loaded = pg.read_pose_graph(
                args.files[0], dialect, init, repair_information=args.repair_information
            )
        else:
            merged = pg.read_pose_graph_sessions(
                args.files, dialect, init, repair_information=args.repair_information
            )
            loaded = merged.loaded
    except ValueError as exc:  # GraphParseError is a ValueError naming the line
        where = f"{args.files[0]}: " if len(args.files) == 1 else ""
        print(f"error: {where}{exc}", file=sys.stderr)
        return 2
    load_seconds = time.perf_counter() - t0
    name = " + ".join(args.files)
    graph = loaded.graph
    edges = graph.edges()
    loop_closures = int(edges.is_loop_closure.sum())
    if robust is not None:
        kernel = {"huber": pg.RobustKernel.HUBER, "cauchy": pg.RobustKernel.CAUCHY}.get(
            robust[0], pg.RobustKernel.DCS
        )
        graph.set_edge_losses(np.flatnonzero(edges.is_loop_closure), kernel, robust[1])

    summary = graph.optimize(options)
    report: dict[str, Any] = {
        "file": args.files[0] if merged is None else None,
        "files": args.files,
        "dimension": graph.dimension,
        "nodes": graph.num_nodes,
        "edges": graph.num_edges,
        "loop_closures": loop_closures,
        "init": args.init if loaded.num_vertices > 0 or args.init != "file" else "odometry",
        "format": loaded.format.name.lower(),
        "format_note": loaded.format_note,
        "skipped_lines": loaded.skipped_tags,
        "repaired_information": loaded.repaired_edges,
        "initial_error": summary.initial_error,
        "final_error": summary.final_error,
        "final_cost": summary.final_cost,
        "iterations": summary.iterations,
        "solve_seconds": summary.solve_seconds,
        "load_seconds": load_seconds,
        "termination": summary.termination,
        "message": summary.message,
        "rejected_loop_closures": len(summary.rejected_edges),
        "profile": dataclasses.asdict(summary.profile),
    }
    if merged is not None:
        report.update(_merge_report(merged))
    if args.out:
        fmt = "toro" if args.out.endswith(".graph") else "g2o"
        try:
            graph.write(args.out, fmt)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        report["out"] = args.out

    if args.json:
        from cslam_hil.cli.jsonl import report_json

        print(report_json(report))
    else:
        print(
            f"{name}: SE({graph.dimension}) {graph.num_nodes} nodes, {graph.num_edges} "
            f"edges ({loop_closures} loop closures), read in {load_seconds:.3f} s"
        )
        print(
            f"error {summary.initial_error:.6g} -> {summary.final_error:.6g} in "
            f"{summary.iterations} iterations, {summary.solve_seconds:.3f} s "
            f"({summary.termination}: {summary.message})"
        )
        if merged is not None:
            _print_sessions(merged)
        if args.reject_outliers:
            print(f"switched off {len(summary.rejected_edges)} loop closures as outliers")
        if loaded.format_note:
            print(loaded.format_note)
        if loaded.skipped_tags:
            print(f"skipped non-pose-graph lines: {loaded.skipped_tags}")
    return 1 if summary.termination == "failure" else 0


def _merge_report(merged: MergedGraph) -> dict[str, Any]:
    from cslam_hil.core.pose_graph import node_label

    return {
        "sessions": [dataclasses.asdict(s) for s in merged.sessions],
        "duplicate_edges": merged.duplicate_edges,
        "conflicting_edges": merged.conflicting_edges,
        "inter_session_edges": merged.inter_session_edges,
        "components": merged.components,
        "anchors": [node_label(a) for a in merged.anchors],
    }


def _print_sessions(merged: MergedGraph) -> None:
    for s in merged.sessions:
        prefix = f" (keys {s.key_prefix}*)" if s.key_prefix else ""
        print(
            f"  session {s.name}{prefix}: {s.vertices} vertices, {s.edges} edges, "
            f"{s.inter_session_edges} inter-session, {s.duplicate_edges} duplicates dropped"
        )
    print(
        f"merged: {merged.duplicate_edges} duplicate edges dropped, {merged.conflicting_edges} "
        f"conflicting kept, {merged.inter_session_edges} inter-session edges, "
        f"{merged.components} component(s)"
    )
