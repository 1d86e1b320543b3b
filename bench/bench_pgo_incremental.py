"""Incremental pose-graph optimization: ours (local window + periodic global solve) vs GTSAM
iSAM2, both fed the same stream one pose at a time.

    .venv/bin/python bench/bench_pgo_incremental.py [--graphs NAME ...]

Stream: node k arrives with every edge whose later endpoint is k (its odometry edge and its
loop closures to earlier nodes); its initial guess is the tool's own current estimate of
node k-1 composed with the odometry measurement. Time per insertion: for ours, adding the
node and edges plus update(); for iSAM2, its update() call (the guess lookup excluded).
Final error: GTSAM's graph error of each tool's final estimate after the whole stream (ours
after finish(), the warm-started global solve), against the batch optimum.
Targets (issue 5): ours p99 <= iSAM2 p99; final error within 0.1 % of the batch optimum.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import itertools
import sys
import time
from pathlib import Path

import gtsam
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pgo_reference import gtsam_between, gtsam_pose, gtsam_prior

from cslam_hil.core import (
    IncrementalOptions,
    IncrementalPoseGraph,
    PoseGraphOptions,
    read_pose_graph,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
GRAPHS = [
    "pose_graphs_2d/intel.g2o",
    "pose_graphs_2d/input_M3500_g2o.g2o",
    "pose_graphs_2d/FR079_P_toro.graph",
    "pose_graphs_3d/kitti_05.g2o",
]


def compose2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = np.cos(a[2]), np.sin(a[2])
    th = np.arctan2(np.sin(a[2] + b[2]), np.cos(a[2] + b[2]))
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], th])


def stream(graph) -> list[tuple[int, np.ndarray, list[int]]]:  # type: ignore[no-untyped-def]
    """(node id, odometry measurement from the previous id, edge indices) per arrival."""
    e = graph.edges()
    later = np.maximum(e.from_ids, e.to_ids)
    order = np.argsort(later, kind="stable")
    ids = graph.node_ids()
    by_node: dict[int, list[int]] = {}
    for k in order:
        by_node.setdefault(int(later[k]), []).append(int(k))
    out = []
    for prev, node in itertools.pairwise(ids):
        ks = by_node.get(int(node), [])
        odo = next(
            (e.measurements[k] for k in ks if e.from_ids[k] == prev and e.to_ids[k] == node), None
        )
        if odo is None:
            raise ValueError(f"node {node} has no odometry edge from {prev}")
        out.append((int(node), odo, ks))
    return out


def pct(a: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(a), q))


def run(name: str) -> dict[str, float]:
    loaded = read_pose_graph(DATA / name)
    batch = loaded.graph
    edges = batch.edges()
    ids = batch.node_ids()
    first = int(ids[0])
    arrivals = stream(batch)
    optimum = batch.optimize(PoseGraphOptions(function_tolerance=1e-12)).final_error

    # --- ours
    inc = IncrementalPoseGraph(2, IncrementalOptions())
    inc.add_node(first, [0.0, 0.0, 0.0])
    est = {first: np.zeros(3)}
    ours_t = []
    view = inc.graph
    last = np.zeros(3)
    for node, odo, ks in arrivals:
        guess = compose2(last, odo)
        t0 = time.perf_counter()
        inc.add_node(node, guess)
        for k in ks:
            inc.add_edge(
                int(edges.from_ids[k]),
                int(edges.to_ids[k]),
                edges.measurements[k],
                edges.information[k],
            )
        inc.update()
        ours_t.append(time.perf_counter() - t0)
        last = view.poses()[-1]
    online_error = view.error()
    t0 = time.perf_counter()
    inc.finish()
    finish_s = time.perf_counter() - t0
    ours_final = view.error()
    del est

    # --- iSAM2
    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    g0 = gtsam.NonlinearFactorGraph()
    v0 = gtsam.Values()
    v0.insert(first, gtsam.Pose2(0, 0, 0))
    g0.add(gtsam_prior(first, np.zeros(3)))
    isam.update(g0, v0)
    isam_t = []
    isam_failed_at = -1
    all_factors = gtsam.NonlinearFactorGraph()
    all_factors.add(gtsam_prior(first, np.zeros(3)))
    prev_id = first
    for node, odo, ks in arrivals:
        p = isam.calculateEstimatePose2(prev_id)
        guess = compose2(np.array([p.x(), p.y(), p.theta()]), odo)
        nf = gtsam.NonlinearFactorGraph()
        for k in ks:
            f = gtsam_between(
                int(edges.from_ids[k]),
                int(edges.to_ids[k]),
                edges.measurements[k],
                edges.information[k],
                False,
            )
            nf.add(f)
            all_factors.add(f)
        nv = gtsam.Values()
        nv.insert(node, gtsam_pose(guess))
        t0 = time.perf_counter()
        try:
            isam.update(nf, nv)
        except RuntimeError:  # GTSAM's Cholesky: "indeterminate linear system"
            isam_failed_at = node
            break
        isam_t.append(time.perf_counter() - t0)
        prev_id = node
    isam_final = all_factors.error(isam.calculateEstimate()) if isam_failed_at < 0 else float("nan")
    return {
        "n": len(arrivals),
        "ours_p50": pct(ours_t, 50),
        "ours_p99": pct(ours_t, 99),
        "ours_max": max(ours_t),
        "ours_total": sum(ours_t),
        "finish": finish_s,
        "isam_p50": pct(isam_t, 50),
        "isam_p99": pct(isam_t, 99),
        "isam_max": max(isam_t),
        "isam_total": sum(isam_t),
        "optimum": optimum,
        "ours_online": online_error,
        "ours_final": ours_final,
        "isam_final": isam_final,
        "isam_failed_at": isam_failed_at,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--graphs", nargs="*")
    args = parser.parse_args()
    o = IncrementalOptions()
    print(
        f"ours: window {o.window_nodes} nodes x {o.local_max_iterations} LM iterations, global "
        f"solve every {o.global_every} insertions (<= {o.global_max_iterations} iterations, "
        f"<= {o.global_max_seconds} s); iSAM2: default ISAM2Params; OMP_NUM_THREADS="
        f"{os.environ['OMP_NUM_THREADS']}"
    )
    print(
        f"{'graph':24s} {'ins':>5s} | {'ours p50':>8s} {'p99':>7s} {'max':>7s} {'total':>7s} "
        f"{'finish':>7s} | {'iSAM2 p50':>9s} {'p99':>7s} {'max':>7s} {'total':>7s} | "
        f"{'p99 ratio':>9s} | {'batch opt':>10s} {'ours end':>10s} {'ours fin':>10s} "
        f"{'iSAM2 fin':>10s} {'ours dE':>8s} {'iSAM2 dE':>8s}"
    )
    misses = []
    for name in GRAPHS:
        if args.graphs and not any(s in name for s in args.graphs):
            continue
        r = run(name)
        ratio = r["ours_p99"] / r["isam_p99"]
        d_ours = (r["ours_final"] - r["optimum"]) / r["optimum"]
        d_isam = (r["isam_final"] - r["optimum"]) / r["optimum"]
        ms = 1e3
        print(
            f"{name.split('/')[-1]:24s} {int(r['n']):5d} | {r['ours_p50'] * ms:8.2f} "
            f"{r['ours_p99'] * ms:7.2f} {r['ours_max'] * ms:7.1f} {r['ours_total']:7.2f} "
            f"{r['finish']:7.2f} | {r['isam_p50'] * ms:9.2f} {r['isam_p99'] * ms:7.2f} "
            f"{r['isam_max'] * ms:7.1f} {r['isam_total']:7.2f} | {ratio:9.2f} | "
            f"{r['optimum']:10.5g} {r['ours_online']:10.5g} {r['ours_final']:10.5g} "
            f"{r['isam_final']:10.5g} {d_ours:8.1e} {d_isam:8.1e}",
            flush=True,
        )
        if r["isam_failed_at"] >= 0:
            print(
                f"  iSAM2 failed at node {int(r['isam_failed_at'])} (indeterminate linear "
                f"system); its columns cover the insertions before that"
            )
        if ratio > 1.0 or d_ours > 1e-3:
            misses.append(name)
    print()
    print(
        "times in ms except total/finish (s); 'ours end' = error of the online estimate after "
        "the last insertion, before finish(); dE = (final - batch optimum) / batch optimum"
    )
    print("targets missed on: " + ", ".join(misses) if misses else "targets met on every graph")
    return 0


if __name__ == "__main__":
    sys.exit(main())
