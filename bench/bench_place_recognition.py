"""Place recognition on the shared CARMEN logs: precision-recall of HALOC and Scan Context
against true loops, the inlier counts of verified true and false candidates (where
``min_inliers`` comes from), and the query time against the number of keyframes.

    .venv/bin/python bench/bench_place_recognition.py [--logs intel aces mit-csail]
        [--out bench-out/place_recognition.png] [--keyframes slam|odometry]

Keyframes and the converged trajectory come from ``run_graph_slam`` (what ``cslam-hil
graph-slam`` runs); ``--keyframes odometry`` takes every 0.5 m / 0.3 rad of raw odometry
instead (quicker, but its "truth" drifts). A pair of keyframes is a true loop when their
converged poses are within 1 m and 30 degrees. Each keyframe queries the keyframes before it,
the most recent ``exclude_recent_keyframes`` excepted; the top-1 candidate is a prediction at
every distance threshold, as in the Scan Context paper's evaluation: a true positive when it
is a true loop, a false positive otherwise; recall is over the queries that have a true
loop among the admissible keyframes. Printed per log and descriptor: recall at precision 1.0
and the area under the PR curve. The figure draws the curves and the query times.
Query time: synthetic descriptors (random hashes, contexts of random scans), databases
of 100 to 10 000 keyframes, the fast path against the brute-force reference.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cslam_hil.core import se2
from cslam_hil.core.place_recognition import (
    HalocDatabase,
    HalocOptions,
    LoopVerificationOptions,
    RetrievalOptions,
    ScanContextDatabase,
    ScanContextOptions,
    ScanKeypointOptions,
    extract_scan_keypoints,
    make_scan_context,
    verify_loop,
)
from cslam_hil.graphslam import read_carmen
from cslam_hil.graphslam.pipeline import run_graph_slam
from cslam_hil.graphslam.sources import LaserLog

DATA = Path(
    os.environ.get("CSLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)
LOGS = DATA / "carmen_laser_logs"
FloatArray = npt.NDArray[np.float64]

TRUE_LOOP_M = 1.0
TRUE_LOOP_RAD = math.radians(30.0)


@dataclass
class Keyframes:
    poses: FloatArray  # (K, 3) converged robot poses
    scans: list[FloatArray]  # (2, N) laser frame, beam order
    stamps_ns: list[int]
    source: str


def _scan(log: LaserLog, i: int) -> FloatArray:
    return np.ascontiguousarray(log.records[i].points_m().T)


def keyframes_from_slam(log: LaserLog) -> Keyframes:
    result = run_graph_slam(log)
    idx = [int(i) for i in result.keyframe_record_index]
    return Keyframes(
        poses=np.asarray(result.poses, dtype=np.float64),
        scans=[_scan(log, i) for i in idx],
        stamps_ns=[round(log.records[i].t_s * 1e9) for i in idx],
        source=f"run_graph_slam ({len(result.accepted_closures)} closures accepted)",
    )


def keyframes_from_outputs(log: LaserLog, out_dir: Path) -> Keyframes:
    """The keyframes of an earlier ``cslam-hil graph-slam`` run (its ``trajectory.tum``)."""
    tum = np.loadtxt(out_dir / "trajectory.tum", ndmin=2)
    times = np.array([r.t_s for r in log.records])
    idx = [int(i) for i in np.searchsorted(times, tum[:, 0] - 1e-6)]
    if any(abs(times[i] - t) > 1e-5 for i, t in zip(idx, tum[:, 0], strict=True)):
        raise ValueError(f"{out_dir}: keyframe times do not match the log's scans")
    yaw = 2.0 * np.arctan2(tum[:, 6], tum[:, 7])
    return Keyframes(
        poses=np.column_stack([tum[:, 1], tum[:, 2], yaw]),
        scans=[_scan(log, i) for i in idx],
        stamps_ns=[round(log.records[i].t_s * 1e9) for i in idx],
        source=f"graph-slam outputs in {out_dir}",
    )


def keyframes_from_odometry(log: LaserLog, step_m: float = 0.5, step_rad: float = 0.3) -> Keyframes:
    idx: list[int] = []
    last: tuple[float, float, float] | None = None
    for i, rec in enumerate(log.records):
        p = rec.odom_pose
        if last is None or (
            math.hypot(p[0] - last[0], p[1] - last[1]) >= step_m
            or abs(float(se2.wrap_angle(p[2] - last[2]))) >= step_rad
        ):
            idx.append(i)
            last = p
    return Keyframes(
        poses=np.array([log.records[i].odom_pose for i in idx], dtype=np.float64),
        scans=[_scan(log, i) for i in idx],
        stamps_ns=[round(log.records[i].t_s * 1e9) for i in idx],
        source="raw odometry (truth drifts)",
    )


def true_loops(poses: FloatArray, exclude: int) -> list[set[int]]:
    """For each keyframe, the admissible earlier keyframes within 1 m and 30 degrees."""
    out: list[set[int]] = []
    for i in range(poses.shape[0]):
        j = np.arange(max(0, i - exclude))
        d = np.hypot(poses[j, 0] - poses[i, 0], poses[j, 1] - poses[i, 1])
        a = np.abs(se2.wrap_angle(poses[j, 2] - poses[i, 2]))
        out.append({int(x) for x in j[(d <= TRUE_LOOP_M) & (a <= TRUE_LOOP_RAD)]})
    return out


@dataclass
class Curve:
    precision: FloatArray
    recall: FloatArray
    recall_at_p1: float
    auc: float
    positives: int


def pr_curve(top1: list[tuple[int, float]], truth: list[set[int]]) -> Curve:
    """PR over distance thresholds of each query's top-1 candidate (index -1: none)."""
    positives = sum(1 for t in truth if t)
    rows = [(d, j in truth[i]) for i, (j, d) in enumerate(top1) if j >= 0]
    rows.sort(key=lambda r: r[0])
    tp = np.cumsum([1 if ok else 0 for _, ok in rows], dtype=np.float64)
    fp = np.cumsum([0 if ok else 1 for _, ok in rows], dtype=np.float64)
    precision = tp / np.maximum(tp + fp, 1.0)
    recall = tp / max(positives, 1)
    at_p1 = float(recall[precision >= 1.0].max()) if np.any(precision >= 1.0) else 0.0
    # Area under the interpolated curve (precision made non-increasing in recall).
    interp = np.maximum.accumulate(precision[::-1])[::-1]
    r = np.concatenate([[0.0], recall])
    auc = float(np.sum(np.diff(r) * interp))
    return Curve(precision, recall, at_p1, auc, positives)


def evaluate_log(name: str, kf: Keyframes, retrieval: RetrievalOptions) -> dict[str, object]:
    kp_opts = ScanKeypointOptions()
    haloc_opts = HalocOptions()
    hasher = haloc_opts.hasher(kp_opts.descriptor_size)
    sc_opts = ScanContextOptions()
    hdb = HalocDatabase(haloc_opts.hash_size, retrieval)
    sdb = ScanContextDatabase(sc_opts, retrieval)
    truth = true_loops(kf.poses, retrieval.exclude_recent_keyframes)
    keypoints = []
    top1_h: list[tuple[int, float]] = []
    top1_s: list[tuple[int, float]] = []
    topk_h: list[list[int]] = []
    t_extract = 0.0
    for i, scan in enumerate(kf.scans):
        t0 = time.perf_counter()
        kp = extract_scan_keypoints(scan, kp_opts)
        h = hasher.hash(kp)
        sc = make_scan_context(scan, sc_opts)
        t_extract += time.perf_counter() - t0
        keypoints.append(kp)
        ch = hdb.query(h, kf.stamps_ns[i])
        cs = sdb.query(sc, kf.stamps_ns[i])
        top1_h.append((ch[0].index, ch[0].distance) if ch else (-1, math.inf))
        top1_s.append((cs[0].index, cs[0].distance) if cs else (-1, math.inf))
        topk_h.append([c.index for c in ch])
        hdb.add(i, kf.stamps_ns[i], h)
        sdb.add(i, kf.stamps_ns[i], sc)
    # Verification of HALOC's top-k with the minimum lowered to 3 and the ambiguity test off:
    # the raw inlier counts of true and false candidates.
    raw = LoopVerificationOptions(min_inliers=3, second_hypothesis_ratio=10.0)
    true_inl: list[int] = []
    false_inl: list[int] = []
    accepted_true = accepted_false = 0
    default = LoopVerificationOptions()
    for i, cands in enumerate(topk_h):
        for j in cands:
            r = verify_loop(keypoints[i], keypoints[j], raw)
            (true_inl if j in truth[i] else false_inl).append(r.inliers)
            d = verify_loop(keypoints[i], keypoints[j], default)
            if d.accepted:
                if j in truth[i]:
                    accepted_true += 1
                else:
                    accepted_false += 1
    n_kp = np.array([len(k) for k in keypoints])
    return {
        "name": name,
        "keyframes": len(kf.scans),
        "source": kf.source,
        "keypoints_median": float(np.median(n_kp)) if n_kp.size else 0.0,
        "extract_ms": 1e3 * t_extract / max(1, len(kf.scans)),
        "haloc": pr_curve(top1_h, truth),
        "scan_context": pr_curve(top1_s, truth),
        "true_inliers": np.array(true_inl),
        "false_inliers": np.array(false_inl),
        "accepted_true": accepted_true,
        "accepted_false": accepted_false,
    }


def _best_of(f: Callable[[], object], repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def query_times(sizes: list[int]) -> list[tuple[int, float, float, float, float]]:
    """(size, HALOC fast, HALOC brute, SC fast, SC brute) query times in ms."""
    rng = np.random.default_rng(1)
    haloc_opts = HalocOptions()
    sc_opts = ScanContextOptions()
    retrieval = RetrievalOptions(exclude_recent_keyframes=0)
    out = []
    # Contexts of random 180-beam scans (one return per beam, 0.5-19 m): the shift search
    # costs the same whatever the scene, so their content does not matter for timing.
    bearings = np.linspace(-np.pi / 2, np.pi / 2, 180)
    pts = []
    for _ in range(200):
        r = rng.uniform(0.5, 19.0, bearings.size)
        pts.append(np.vstack([r * np.cos(bearings), r * np.sin(bearings)]))
    contexts = [make_scan_context(p, sc_opts) for p in pts]
    for n in sizes:
        hdb = HalocDatabase(haloc_opts.hash_size, retrieval)
        sdb = ScanContextDatabase(sc_opts, retrieval)
        hashes = rng.normal(0.0, 0.1, (n, haloc_opts.hash_size)).astype(np.float32)
        for i in range(n):
            hdb.add(i, i, hashes[i])
            sdb.add(i, i, contexts[i % len(contexts)])
        q = hashes[n // 2] + np.float32(0.01)
        qc = contexts[7]
        reps = 20 if n <= 1000 else 5
        hf = _best_of(partial(hdb.query, q, 0), reps)
        hb = _best_of(partial(hdb.query, q, 0, brute_force=True), reps)
        sf = _best_of(partial(sdb.query, qc, 0), reps)
        sb = _best_of(partial(sdb.query, qc, 0, brute_force=True), 3 if n > 1000 else reps)
        out.append((n, 1e3 * hf, 1e3 * hb, 1e3 * sf, 1e3 * sb))
    return out


def _percentiles(values: object) -> str:
    x = np.asarray(values, dtype=np.int64)
    if x.size == 0:
        return "none"
    p = np.percentile(x, [50, 90, 99, 100])
    return f"n={x.size} median {p[0]:.0f} p90 {p[1]:.0f} p99 {p[2]:.0f} max {p[3]:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--logs", nargs="+", default=["intel", "aces", "mit-csail"])
    ap.add_argument("--keyframes", choices=["slam", "odometry"], default="slam")
    ap.add_argument(
        "--from-outputs",
        type=Path,
        help="take keyframes and converged poses from DIR/LOG/trajectory.tum "
        "(bench_graph_slam.py --out DIR) instead of running graph SLAM again",
    )
    ap.add_argument("--out", type=Path, default=Path("bench-out/place_recognition.png"))
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000, 3000, 10000])
    args = ap.parse_args()
    retrieval = RetrievalOptions()
    results = []
    for name in args.logs:
        path = LOGS / f"{name}.clf.bz2"
        if not path.exists():
            print(f"{name}: {path} not found, skipped")
            continue
        log = read_carmen(path)
        t0 = time.perf_counter()
        if args.from_outputs is not None:
            kf = keyframes_from_outputs(log, args.from_outputs / name)
        elif args.keyframes == "slam":
            kf = keyframes_from_slam(log)
        else:
            kf = keyframes_from_odometry(log)
        print(
            f"{name}: {len(kf.scans)} keyframes from {kf.source} "
            f"in {time.perf_counter() - t0:.0f} s"
        )
        res = evaluate_log(name, kf, retrieval)
        results.append(res)
        for key in ("haloc", "scan_context"):
            c = res[key]
            assert isinstance(c, Curve)
            print(
                f"  {key:12s} recall@P=1 {c.recall_at_p1:.3f}  AUC {c.auc:.3f}  "
                f"(queries with a true loop: {c.positives})"
            )
        print(
            f"  keypoints per scan (median) {res['keypoints_median']:.0f}; "
            f"keypoints + hash + context {res['extract_ms']:.2f} ms per keyframe"
        )
        print(
            f"  HALOC top-{retrieval.k} verified, inliers of true loops:  "
            f"{_percentiles(res['true_inliers'])}"
        )
        print(
            f"  HALOC top-{retrieval.k} verified, inliers of false pairs: "
            f"{_percentiles(res['false_inliers'])}"
        )
        print(
            f"  accepted with the defaults: {res['accepted_true']} true, "
            f"{res['accepted_false']} false"
        )
    times = query_times(args.sizes)
    print("query time, ms (best of repeats; one thread)")
    print(f"  {'keyframes':>9s} {'HALOC':>8s} {'brute':>8s} {'SC':>8s} {'SC brute':>9s}")
    for n, hf, hb, sf, sb in times:
        print(f"  {n:9d} {hf:8.3f} {hb:8.3f} {sf:8.3f} {sb:9.2f}")
    _figure(results, times, args.out)
    print(f"figure: {args.out}")


def _figure(
    results: list[dict[str, object]], times: list[tuple[int, float, float, float, float]], out: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(results) + 1
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.8))
    axes = np.atleast_1d(axes)
    for ax, res in zip(axes, results, strict=False):
        for key, label in (("haloc", "HALOC"), ("scan_context", "Scan Context")):
            c = res[key]
            assert isinstance(c, Curve)
            ax.plot(c.recall, c.precision, label=f"{label} (AUC {c.auc:.2f})")
        ax.set_title(f"{res['name']} ({res['keyframes']} keyframes)")
        ax.set_xlabel("recall")
        ax.set_ylabel("precision")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.legend(loc="lower left", fontsize=8)
    ax = axes[-1]
    t = np.array(times)
    for col, label in (
        (1, "HALOC"),
        (2, "HALOC brute force"),
        (3, "Scan Context"),
        (4, "SC brute force"),
    ):
        ax.loglog(t[:, 0], t[:, col], marker="o", label=label)
    ax.set_xlabel("keyframes in the database")
    ax.set_ylabel("query time, ms")
    ax.set_title("query time")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
