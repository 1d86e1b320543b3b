"""Batch pose-graph solve times: ours (Ceres LM, CHOLMOD) vs GTSAM LM, GTSAM Gauss-Newton
and g2o LM (g2opy), side by side in one run, single thread, same data, same start, same
stopping rule (relative error decrease below 1e-6, at most 100 iterations).

    .venv/bin/python bench/bench_pgo.py [--repeat N] [--graphs NAME ...] [--skip-slow]

Times are the best of N runs (the machine is shared; the minimum is the least disturbed).
Ours includes building the Ceres problem; GTSAM's and g2o's exclude building their graphs.
Errors are GTSAM's graph error (0.5 sum r^T Omega r, r = Log(Z^-1 Xi^-1 Xj)) of each
result. Targets (issue 5): ours <= 0.5 x GTSAM LM and <= the fastest peer on every graph.
"""

from __future__ import annotations

import os

# Single thread for every tool: CHOLMOD's OpenMP and any BLAS threads too.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pgo_reference import Run, g2o_available, run_g2o, run_gtsam, to_gtsam

from cslam_hil.core import (
    GraphFormat,
    InitMode,
    PoseGraphOptions,
    read_pose_graph,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
REL_TOL = 1e-6
MAX_IT = 100

# name, format, init. torus3D and input_INTEL start from the spanning tree (see
# tests/core/test_pose_graph.py for why); cubicle's indefinite information is repaired.
GRAPHS = [
    ("pose_graphs_2d/CSAIL.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/CSAIL_P_toro.graph", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/FR079_P_toro.graph", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/FRH_P_toro.graph", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/MIT.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/input_MITb_g2o.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/intel.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/input_INTEL_g2o.g2o", GraphFormat.AUTO, InitMode.SPANNING_TREE),
    ("pose_graphs_2d/input_M3500_g2o.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/manhattan.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/gtsam_example.graph", GraphFormat.GTSAM_GRAPH, InitMode.FILE),
    ("pose_graphs_2d/gtsam_pose2example.txt", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/gtsam_w100.graph", GraphFormat.GTSAM_GRAPH, InitMode.FILE),
    ("pose_graphs_3d/kitti_00.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/kitti_02.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/kitti_05.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/tinyGrid3D.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/smallGrid3D.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/gtsam_pose3example.txt", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/gtsam_pose3example-grid.txt", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/cubicle.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/torus3D.g2o", GraphFormat.AUTO, InitMode.SPANNING_TREE),
    ("pose_graphs_2d/ais2klinik.g2o", GraphFormat.AUTO, InitMode.FILE),
]
SLOW = {  # GTSAM LM takes minutes here: one run each
    "pose_graphs_2d/ais2klinik.g2o",
    "pose_graphs_3d/cubicle.g2o",
    "pose_graphs_3d/torus3D.g2o",
}


def run_ours(path: Path, fmt: GraphFormat, init: InitMode, repeat: int) -> tuple[Run, object]:
    loaded = read_pose_graph(path, fmt, init, repair_information=True)
    graph = loaded.graph
    start = graph.poses()
    options = PoseGraphOptions(function_tolerance=REL_TOL, max_iterations=MAX_IT)
    best = math.inf
    summary = None
    for _ in range(repeat):
        graph.set_poses(start)
        summary = graph.optimize(options)
        best = min(best, summary.solve_seconds)
    assert summary is not None
    graph.set_poses(start)
    return Run(best, summary.iterations, summary.final_error), graph


def best_of(fn: Callable[[], Run], repeat: int) -> Run:
    return min((fn() for _ in range(repeat)), key=lambda r: r.seconds)


def _gtsam_run(factors: object, values: object, method: str) -> Run:
    return run_gtsam(factors, values, method, REL_TOL, MAX_IT)[0]


def _g2o_run(graph: object) -> Run:
    return run_g2o(graph, REL_TOL, MAX_IT)[0]  # type: ignore[arg-type]


def fmt_run(r: Run | None) -> str:
    if r is None:
        return f"{'n/a':>26}"
    if r.note:
        return f"{r.note[:26]:>26}"
    return f"{r.seconds * 1e3:9.1f} {r.iterations:4d} {r.error:12.6g}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--graphs", nargs="*", help="substrings of graph names to run")
    parser.add_argument("--skip-slow", action="store_true", help="skip ais2klinik")
    args = parser.parse_args()
    g2o_reason = g2o_available()

    header = (
        f"{'graph':32s} {'nodes':>6s} {'edges':>6s} | {'ours ms':>9s} {'it':>4s} {'error':>12s} |"
        f" {'GTSAM LM ms':>9s} {'it':>4s} {'error':>12s} | {'GTSAM GN ms':>9s} {'it':>4s}"
        f" {'error':>12s} | {'g2o LM ms':>9s} {'it':>4s} {'error':>12s} | {'/LM':>5s}"
        f" {'/best':>5s} {'dErr':>8s}"
    )
    print(
        f"stopping rule: relative decrease < {REL_TOL:g}, <= {MAX_IT} iterations; "
        f"best of {args.repeat}; OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}"
    )
    if g2o_reason:
        print(f"g2o column empty: {g2o_reason}")
    print(header)
    print("-" * len(header))
    misses = []
    for name, fmt, init in GRAPHS:
        if args.graphs and not any(s in name for s in args.graphs):
            continue
        if args.skip_slow and name in SLOW:
            continue
        path = DATA / name
        ours, graph = run_ours(path, fmt, init, args.repeat)
        factors, values = to_gtsam(graph)  # type: ignore[arg-type]
        reps = 1 if name in SLOW else args.repeat
        lm = best_of(partial(_gtsam_run, factors, values, "lm"), reps)
        gn = best_of(partial(_gtsam_run, factors, values, "gn"), reps)
        g2o = None if g2o_reason else best_of(partial(_g2o_run, graph), reps)
        # A peer counts for "fastest" only at equal final error (within 0.1 % of ours, or
        # lower): a solver that stops early at a worse point is not faster at the job.
        peers = [
            r
            for r in (lm, gn, g2o)
            if r is not None
            and not r.note
            and math.isfinite(r.error)
            and r.error <= ours.error * (1 + 1e-3) + 1e-9
        ]
        fastest = min(r.seconds for r in peers) if peers else math.inf
        ratio_lm = ours.seconds / lm.seconds if not lm.note else math.nan
        ratio_best = ours.seconds / fastest
        d_err = (ours.error - lm.error) / lm.error if not lm.note and lm.error > 0 else math.nan
        print(
            f"{name.split('/')[-1]:32s} {graph.num_nodes:6d} {graph.num_edges:6d} |"  # type: ignore[attr-defined]
            f" {fmt_run(ours)} | {fmt_run(lm)} | {fmt_run(gn)} | {fmt_run(g2o)} |"
            f" {ratio_lm:5.2f} {ratio_best:5.2f} {d_err:8.1e}",
            flush=True,
        )
        if not (ratio_lm <= 0.5) or not (ratio_best <= 1.0):
            misses.append((name, ratio_lm, ratio_best))
    print()
    print(
        "/LM = ours / GTSAM LM time (target <= 0.5); /best = ours / fastest peer that reached"
        " ours' final error within 0.1 % (target <= 1; 0.00 when none did);"
    )
    print("dErr = (ours - GTSAM LM) / GTSAM LM final error.")
    if misses:
        print(
            "targets missed on: "
            + ", ".join(f"{n} (/LM {a:.2f}, /best {b:.2f})" for n, a, b in misses)
        )
    else:
        print("targets met on every graph")
    print_reading_speed(args.repeat)
    return 0


def print_reading_speed(repeat: int) -> None:
    """File reading (parse + initialization) speed of the largest 2D and 3D files."""
    print()
    print(f"{'file reading':32s} {'MB':>6s} {'ms':>8s} {'MB/s':>7s}  (best of {repeat})")
    for name in ("pose_graphs_2d/ais2klinik.g2o", "pose_graphs_3d/kitti_00.g2o"):
        path = DATA / name
        best = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            read_pose_graph(path)
            best = min(best, time.perf_counter() - t0)
        mb = path.stat().st_size / 1e6
        print(f"{name.split('/')[-1]:32s} {mb:6.2f} {best * 1e3:8.1f} {mb / best:7.1f}")


if __name__ == "__main__":
    sys.exit(main())
