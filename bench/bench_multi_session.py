"""Multi-session graph SLAM on the shared CARMEN logs: judging the inter-session closures,
the paper-style table, and the cost as sessions are added (docs/multi-session.md).

    # the outputs of a split run, judged against a single-session run of the whole log
    cslam-hil graph-slam LOG --split 3 --out OUT
    cslam-hil graph-slam LOG --out SINGLE
    .venv/bin/python bench/bench_multi_session.py judge OUT SINGLE/trajectory_scans.tum

    # time per keyframe and descriptor memory, 2..8 sessions of a log (the default, as
    # `make bench` runs it: the first 3000 scans of intel)
    .venv/bin/python bench/bench_multi_session.py cost [LOG] [--records 3000] --sessions 2 4 8

A closure is wrong when its transform differs from the single-session solution's relative
pose of the same two scans by more than 0.5 m or 5 degrees (a verified closure of a true
place is within a few centimetres; the single-session solution is itself a few centimetres
off, ACES 0.038 m by the relations).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from cslam_hil.core import se2

WRONG_M = 0.5
WRONG_DEG = 5.0


def _read_tum(path: Path) -> dict[str, np.ndarray]:
    out = {}
    for line in path.read_text().splitlines():
        f = line.split()
        if len(f) != 8:
            continue
        yaw = 2.0 * math.atan2(float(f[6]), float(f[7]))
        out[f"{float(f[0]):.6f}"] = np.array([float(f[1]), float(f[2]), yaw])
    return out


def judge(out: Path, truth_path: Path) -> int:
    truth = _read_tum(truth_path)
    doc = json.loads((out / "summary.json").read_text())
    rows = list(csv.DictReader((out / "inter_closures.csv").open()))
    verified = [r for r in rows if r["accepted"] == "1" and r["source"] != "injected"]
    table = []
    wrong = {"verified": 0, "believed": 0}
    missing = 0
    for r in verified:
        a, b = truth.get(r["from_t_s"]), truth.get(r["to_t_s"])
        if a is None or b is None:
            missing += 1
            continue
        z = np.array([float(r["dx_m"]), float(r["dy_m"]), float(r["dtheta_rad"])])
        t_rel = se2.between(a, b)
        e = se2.between(t_rel, z)
        err_m, err_deg = math.hypot(e[0], e[1]), abs(math.degrees(float(e[2])))
        bad = err_m > WRONG_M or err_deg > WRONG_DEG
        wrong["verified"] += bad
        if r["believed"] == "1":
            wrong["believed"] += bad
            opt = (
                None
                if r["opt_dx_m"] == ""
                else np.array(
                    [float(r["opt_dx_m"]), float(r["opt_dy_m"]), float(r["opt_dtheta_rad"])]
                )
            )
            table.append((r, z, opt, t_rel, err_m, err_deg, bad))
    # Retrieval alone: a verified Scan Context candidate is a true place when the two scans
    # are within 1 m and 30 degrees by the truth (the issue-14 definition of a true loop),
    # or near one within 3 m at any heading (the descriptor ignores the heading).
    sc = [r for r in rows if r["source"] == "scan-context"]
    true_place = 0
    near_place = 0
    queries_with_true: set[tuple[str, str]] = set()
    queries: set[tuple[str, str]] = set()
    for r in sc:
        a, b = truth.get(r["from_t_s"]), truth.get(r["to_t_s"])
        queries.add((r["to_session"], r["to_kf"]))
        if a is None or b is None:
            continue
        d = se2.between(a, b)
        near_place += math.hypot(d[0], d[1]) < 3.0
        if math.hypot(d[0], d[1]) < 1.0 and abs(math.degrees(float(d[2]))) < 30.0:
            true_place += 1
            queries_with_true.add((r["to_session"], r["to_kf"]))
    print(f"{out}: components {doc['components']}")
    for e in doc["joins"]:
        print(
            f"  join {e['groups'][0]} + {e['groups'][1]} at t={e['t_s']:.1f} s via "
            f"{e['via_sessions']} ({e['closures']} closures), keyframes {e['keyframes']}"
        )
    print(f"  keyframes until joined: {doc['keyframes_until_joined']}")
    ic = doc["inter_closures"]
    st = doc["stats"]
    print(
        f"  descriptor queries {st['descriptor_queries']:.0f}, candidates verified "
        f"{st['descriptor_verified']:.0f}, accepted {st['descriptor_accepted']:.0f}; "
        f"proximity verified {st['proximity_verified']:.0f}, accepted "
        f"{st['proximity_accepted']:.0f}"
    )
    print(
        f"  Scan Context candidates verified {len(sc)}: {true_place} at a true place "
        f"(1 m, 30 deg), {near_place} within 3 m; {len(queries_with_true)} of {len(queries)} "
        "queries with a verified candidate had a true one"
    )
    print(
        f"  verified {len(verified)} ({wrong['verified']} wrong), believed {ic['believed']} "
        f"({wrong['believed']} wrong), no truth for {missing}; injected {ic['injected']} "
        f"({ic['injected_believed']} believed)"
    )
    print(
        "\n| loop | sessions | keyframes | source | RANSAC/ICP x y th (m, m, deg) | "
        "optimized x y th | truth x y th | error m / deg |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")

    def fmt(p: np.ndarray | None) -> str:
        return "-" if p is None else f"{p[0]:.3f} {p[1]:.3f} {math.degrees(p[2]):.2f}"

    for n, (r, z, opt, t_rel, em, ed, bad) in enumerate(table):
        print(
            f"| {n} | {r['from_session']}-{r['to_session']} | {r['from_kf']}-{r['to_kf']} | "
            f"{r['source']} | {fmt(z)} | {fmt(opt)} | {fmt(t_rel)} | {em:.3f} / {ed:.2f}"
            f"{' WRONG' if bad else ''} |"
        )
    return 1 if wrong["believed"] else 0


DATA = Path(
    os.environ.get("CSLAM_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)


def cost(log_path: Path, counts: list[int], seed: int, records: int) -> int:
    from cslam_hil.graphslam.multisession import (
        MultiSessionOptions,
        move_log,
        random_frames,
        run_multi_session,
        split_log,
    )
    from cslam_hil.graphslam.sources import open_laser_log

    log = open_laser_log(log_path)
    if records > 0:
        log = replace(log, records=log.records[:records])
    print(f"{log_path.name}: {len(log.records)} scans over {log.duration_s:.0f} s")
    print("| sessions | keyframes | per keyframe median ms | p99 ms | descriptor MB | joined |")
    print("| --- | --- | --- | --- | --- | --- |")
    for n in counts:
        parts = split_log(log, n)
        frames = random_frames(n, seed)
        sessions = [move_log(p, f) for p, f in zip(parts, frames, strict=True)]
        t0 = time.perf_counter()
        r = run_multi_session(sessions, MultiSessionOptions())
        wall = time.perf_counter() - t0
        st = r.stats
        kf = sum(s.num_keyframes for s in r.sessions)
        print(
            f"| {n} | {kf} | {1e3 * st['keyframe_median_s']:.1f} | {1e3 * st['keyframe_p99_s']:.1f}"
            f" | {st['descriptor_bytes'] / 1e6:.2f} | {len(r.components())} components, "
            f"{wall:.0f} s |"
        )
        sys.stdout.flush()
    return 0


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="cmd")
    j = sub.add_parser("judge")
    j.add_argument("out", type=Path)
    j.add_argument("truth", type=Path, help="trajectory_scans.tum of a single-session run")
    c = sub.add_parser("cost")
    intel = DATA / "carmen_laser_logs" / "intel.clf.bz2"
    c.add_argument("log", type=Path, nargs="?", default=intel)
    c.add_argument("--sessions", type=int, nargs="+", default=[2, 4, 8])
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--records", type=int, default=3000, help="first N scans (0: all)")
    a = p.parse_args()
    if a.cmd == "judge":
        return judge(a.out, a.truth)
    if a.cmd is None:
        if not intel.is_file():
            print(f"shared logs not found at {intel.parent} (set CSLAM_SHARED_DATA)")
            return 2
        return cost(intel, [2, 4, 8], 0, 3000)
    return cost(a.log, a.sessions, a.seed, a.records)


if __name__ == "__main__":
    sys.exit(main())
