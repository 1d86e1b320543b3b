"""Laser graph SLAM on the shared CARMEN logs: real-time factor on one core, and the ACES
accuracy on its relations (Kümmerle et al. 2009) beside the paper's figures.

    .venv/bin/python bench/bench_graph_slam.py [--logs aces intel mit-csail] [--out DIR]

The real-time factor is the log's duration over the wall time of ``run_graph_slam`` (the
whole pipeline: keyframes, scan matching, place recognition, verification, optimization),
with the process pinned to one core and one thread for every library; reading the log and
writing the outputs are timed apart. ``RTFcpu`` uses the process's CPU time instead, the
figure to trust on a shared machine (wall time there includes other jobs' turns). The ACES
metric is computed on the per-scan trajectory (``trajectory_scans.tum``), on the keyframes
alone, and on the raw odometry (the floor). Each log's finished graph is then replayed
through the back end with 10 % wrong loop closures injected
(:func:`cslam_hil.graphslam.robustness.inject_wrong_closures`): the RMS position difference
from the clean result must stay within 0.05 m, and no injected closure may stay switched on.
Targets (issue 14): real-time factor >= 20 on ACES and intel; ACES translational error
<= 0.044 m (the paper's graph mapping).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from cslam_hil.graphslam import read_carmen
from cslam_hil.graphslam.outputs import GridOptions, scan_poses, write_outputs
from cslam_hil.graphslam.pipeline import run_graph_slam
from cslam_hil.graphslam.relations import RelationErrors, evaluate_relations, read_relations
from cslam_hil.graphslam.robustness import inject_wrong_closures

DATA = Path(
    os.environ.get("CSLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)
LOGS = DATA / "carmen_laser_logs"

# Kümmerle et al. (2009), table of the Freiburg benchmark: mean +- std translational error.
PAPER = {
    "aces": {"scan matching": (0.173, 0.614), "graph mapping": (0.044, 0.044)},
    "intel": {"graph mapping": (0.031, 0.026)},
}
RTF_TARGET = 20.0
ACES_TARGET_M = 0.044
WRONG_FRACTION = 0.1
WRONG_RMS_TARGET_M = 0.05


def _one_core() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError):
        return "not pinned"
    return f"pinned to CPU {cpu}"


def _line(name: str, e: RelationErrors) -> str:
    return (
        f"  {name:<22} {e.translation_mean_m:7.3f} +- {e.translation_std_m:6.3f} m   "
        f"{e.rotation_mean_deg:6.2f} +- {e.rotation_std_deg:6.2f} deg   "
        f"({e.num_matched}/{e.relations} matched)"
    )


def bench(name: str, out: Path | None) -> dict[str, Any]:
    t0 = time.perf_counter()
    log = read_carmen(LOGS / f"{name}.clf.bz2")
    read_s = time.perf_counter() - t0
    t1, c1 = time.perf_counter(), time.process_time()
    result = run_graph_slam(log, None, None)
    run_s, cpu_s = time.perf_counter() - t1, time.process_time() - c1
    row: dict[str, Any] = {
        "log": name,
        "scans": len(log.records),
        "duration_s": log.duration_s,
        "read_s": read_s,
        "run_s": run_s,
        "cpu_s": cpu_s,
        "rtf": log.duration_s / run_s,
        "rtf_cpu": log.duration_s / cpu_s,
        "keyframes": result.num_keyframes,
        "closures": len(result.accepted_closures),
    }
    injected = inject_wrong_closures(result, WRONG_FRACTION)
    true_off = len(injected.switched_off - injected.wrong_edges)
    row["wrong"] = (len(injected.wrong_edges), injected.wrong_kept, true_off, injected.rms_xy_m)
    if out is not None:
        t2 = time.perf_counter()
        write_outputs(out / name, result, log, GridOptions())
        row["write_s"] = time.perf_counter() - t2
    rel_path = LOGS / f"{name}.relations"
    if rel_path.exists():
        rel = read_relations(rel_path)
        t, p = scan_poses(result, log)
        odo_t = np.array([r.t_s for r in log.records])
        odo = np.array([r.odom_pose for r in log.records])
        row["relations"] = {
            "graph slam, every scan": evaluate_relations(t, p, rel),
            "graph slam, keyframes": evaluate_relations(result.keyframe_times_s, result.poses, rel),
            "odometry": evaluate_relations(odo_t, odo, rel),
        }
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--logs", nargs="+", default=["aces", "intel", "mit-csail"])
    parser.add_argument("--out", type=Path, help="also write each log's outputs under DIR")
    args = parser.parse_args()
    if not LOGS.is_dir():
        print(f"shared logs not found at {LOGS} (set CSLAM_SHARED_DATA)")
        return 2
    print(f"graph-SLAM bench, {_one_core()}, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    header = (
        f"{'log':<10} {'scans':>6} {'log s':>8} {'read s':>7} {'wall s':>7} {'cpu s':>7} "
        f"{'RTF':>6} {'RTFcpu':>6}"
    )
    rows = [bench(name, args.out) for name in args.logs]
    print(header + f" {'kf':>6} {'loops':>6}  target RTF >= {RTF_TARGET:.0f}")
    for r in rows:
        ok = "ok" if r["rtf"] >= RTF_TARGET else "BELOW"
        print(
            f"{r['log']:<10} {r['scans']:6d} {r['duration_s']:8.1f} {r['read_s']:7.2f} "
            f"{r['run_s']:7.1f} {r['cpu_s']:7.1f} {r['rtf']:6.1f} {r['rtf_cpu']:6.1f} "
            f"{r['keyframes']:6d} {r['closures']:6d}  {ok}"
        )
    print(f"\n{WRONG_FRACTION:.0%} wrong loop closures injected into each finished graph:")
    for r in rows:
        n, kept, true_off, rms = r["wrong"]
        ok = "ok" if kept == 0 and rms <= WRONG_RMS_TARGET_M else "FAILED"
        print(
            f"  {r['log']:<10} {n:4d} injected, {kept} kept, {true_off} true ones off; "
            f"RMS vs clean {rms:.4f} m "
            f"(target <= {WRONG_RMS_TARGET_M} m): {ok}"
        )
    for r in rows:
        if "relations" not in r:
            continue
        print(f"\n{r['log']}: relations metric (translational, rotational; mean +- std)")
        for label, e in r["relations"].items():
            print(_line(label, e))
        for label, (m, s) in PAPER.get(r["log"], {}).items():
            print(f"  paper: {label:<15} {m:7.3f} +- {s:6.3f} m")
        best = r["relations"]["graph slam, every scan"].translation_mean_m
        if r["log"] == "aces" and math.isfinite(best):
            verdict = "ok" if best <= ACES_TARGET_M else "ABOVE"
            print(f"  target <= {ACES_TARGET_M} m: {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
