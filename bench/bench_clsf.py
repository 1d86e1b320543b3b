"""CLSF cost: fusion time against global map size, local update cost against global map
size, and CLSF against the centralized joint EKF on MRCLAM Dataset 6.

    .venv/bin/python bench/bench_clsf.py [--quick]

1. Fusion of 2 or 5 vehicles' sub-maps (20 features each, half of them duplicates of global
   features) into a global map of 100, 500 and 2000 features: the C++ fusion (block-wise
   transformation, rank-2m update) against the textbook dense formulation in numpy measured in
   the same run (P' = J P J^T with the full J, K = P C^T (C P C^T)^-1, P+ = P - K C P).
2. One local EKF-SLAM step (predict + a 3-observation scan) of a boat whose sub-map holds 20
   features, while the global map holds 100 .. 2000: CLSF's local cost does not depend on the
   global map. The same step in one filter holding the whole map (what a single EKF over the
   global map pays) for comparison.
3. Modes ``clsf`` and ``centralized`` on MRCLAM Dataset 6 (when the shared data is present):
   wall-clock time and team ATE.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from cslam_hil.core.clsf import Clsf, FusionOptions, LocalMap, transform_local_state
from cslam_hil.core.ekf import EkfSlam, EkfSlamOptions

DENSE_MAX_FEATURES = 500
MRCLAM_D6 = Path("/work/shared/data/mrclam/MRCLAM_Dataset6")


def _spd(n: int, rng: np.random.Generator, scale: float) -> np.ndarray:
    """A dense, correlated covariance (rank-10 coupling over a diagonal), cheap to build."""
    a = rng.standard_normal((n, 10)) / np.sqrt(10)
    return scale * (0.5 * (a @ a.T) + np.eye(n))


def _global_map(k: int, n_vehicles: int, rng: np.random.Generator) -> tuple[Clsf, np.ndarray]:
    clsf = Clsf(FusionOptions(association="known_ids"))
    for v in range(n_vehicles):
        clsf.add_vehicle(v, [0.0, 0.0, 0.0], 0.01 * np.eye(3))
    pts = rng.uniform(-500, 500, size=(k, 2))
    lm = LocalMap.create(0, [0.0, 0.0, 0.0], np.arange(k), pts, _spd(3 + 2 * k, rng, 0.05))
    clsf.fuse([lm])
    return clsf, pts


def _local_maps(
    n_vehicles: int, pts: np.ndarray, next_id: int, rng: np.random.Generator
) -> list[LocalMap]:
    maps = []
    for v in range(n_vehicles):
        dup = rng.choice(pts.shape[0], 10, replace=False)
        ids = np.concatenate((dup, next_id + 10 * v + np.arange(10)))
        feats = np.vstack((pts[dup], rng.uniform(-500, 500, size=(10, 2))))
        feats = feats + 0.05 * rng.standard_normal(feats.shape)
        maps.append(LocalMap.create(v, [1.0, 2.0, 0.1], ids, feats, _spd(43, rng, 0.02)))
    return maps


def _dense_reference(clsf: Clsf, maps: list[LocalMap]) -> float:
    """The textbook dense fusion in numpy; returns its wall-clock time."""
    t0 = time.perf_counter()
    x_g, p_g = clsf.state, clsf.covariance
    ng = x_g.size
    n = ng + sum(m.covariance.shape[0] for m in maps)
    p_ism = np.zeros((n, n))
    p_ism[:ng, :ng] = p_g
    jac = np.zeros((n, n))
    jac[:ng, :ng] = np.eye(ng)
    y = np.zeros(n)
    y[:ng] = x_g
    off = ng
    ids_g = {int(i): k for k, i in enumerate(clsf.feature_ids)}
    pairs = []
    for m in maps:
        d = m.covariance.shape[0]
        local = np.concatenate((m.pose, m.features_m.reshape(-1)))
        oi = 3 * m.vehicle_id
        y[off : off + d], j_o, j_l = transform_local_state(x_g[oi : oi + 3], local)
        jac[off : off + d, oi : oi + 3] = j_o
        jac[off : off + d, off : off + d] = j_l
        p_ism[off : off + d, off : off + d] = m.covariance
        for k, i in enumerate(m.feature_ids):
            if int(i) in ids_g:
                pairs.append((off + 3 + 2 * k, clsf.feature_index(ids_g[int(i)])))
        off += d
    p = jac @ p_ism @ jac.T
    c = np.zeros((2 * len(pairs), n))
    for r, (a, b) in enumerate(pairs):
        c[2 * r : 2 * r + 2, a : a + 2] = np.eye(2)
        c[2 * r : 2 * r + 2, b : b + 2] = -np.eye(2)
    k_gain = p @ c.T @ np.linalg.inv(c @ p @ c.T)
    y = y - k_gain @ (c @ y)
    p = p - k_gain @ c @ p
    return time.perf_counter() - t0


def bench_fusion(sizes: list[int]) -> None:
    print("\n1. fusion time against global map size (20 features per sub-map, 10 duplicates)")
    print(f"{'vehicles':>8} {'global':>7} {'CLSF [ms]':>10} {'dense numpy [ms]':>17} {'ratio':>6}")
    rng = np.random.default_rng(1)
    for n_vehicles in (2, 5):
        for k in sizes:
            clsf, pts = _global_map(k, n_vehicles, rng)
            maps = _local_maps(n_vehicles, pts, 10 * k, rng)
            # The dense reference is O(n^3): measured up to DENSE_MAX_FEATURES only.
            t_dense = _dense_reference(clsf, maps) if k <= DENSE_MAX_FEATURES else float("nan")
            s = clsf.fuse(maps)
            assert s.duplicates_found == 10 * n_vehicles
            print(
                f"{n_vehicles:>8} {k:>7} {1e3 * s.elapsed_s:>10.2f} {1e3 * t_dense:>17.1f} "
                f"{t_dense / s.elapsed_s:>6.1f}"
            )


def _ekf_step_time(n_features: int, rng: np.random.Generator, reps: int = 200) -> float:
    ekf = EkfSlam(EkfSlamOptions(association="known"))
    feats = rng.uniform(-20, 20, size=(n_features, 2))
    n = 3 + 2 * n_features
    ekf.set_state(
        np.concatenate(([0.0, 0.0, 0.0], feats.reshape(-1))),
        _spd(n, rng, 0.01),
        np.arange(n_features),
    )
    ids = np.array([0, 1, 2])
    t0 = time.perf_counter()
    for _ in range(reps):
        ekf.predict(0.1, (1.0, 0.0), 0.01)
        d = feats[ids] - ekf.pose[:2]
        z = np.column_stack(
            (np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]) - ekf.pose[2])
        )
        ekf.update_range_bearing(z, ids)
    return (time.perf_counter() - t0) / reps


def bench_local(sizes: list[int]) -> None:
    print("\n2. one local step (predict + 3-observation scan) against global map size")
    print(
        f"{'global':>7} {'CLSF local (20 features) [us]':>30} "
        f"{'one filter over the whole map [us]':>35}"
    )
    rng = np.random.default_rng(2)
    for k in sizes:
        clsf, _ = _global_map(k, 2, rng)
        local = _ekf_step_time(20, rng)  # independent of clsf: the point of the measurement
        whole = _ekf_step_time(k, rng, reps=50)
        print(f"{k:>7} {1e6 * local:>30.1f} {1e6 * whole:>35.1f}")
        del clsf


def bench_mrclam() -> None:
    print("\n3. MRCLAM Dataset 6 raw, robots 1-5")
    if not MRCLAM_D6.is_dir():
        print("   (shared data not present: skipped)")
        return
    from cslam_hil.datasets.mrclam import load_mrclam
    from cslam_hil.eval.mrclam import evaluate
    from cslam_hil.eval.types import EvalSettings

    dataset = load_mrclam(MRCLAM_D6)
    print(f"{'mode':>24} {'runtime [s]':>12} {'team ATE [m]':>13}")
    times = {}
    for mode, sightings in (
        ("clsf", False),
        ("centralized", False),
        ("clsf", True),
        ("centralized", True),
    ):
        t0 = time.perf_counter()
        report = evaluate(dataset, (1, 2, 3, 4, 5), mode, EvalSettings(robot_sightings=sightings))
        dt = time.perf_counter() - t0
        label = mode + (" + sightings" if sightings else "")
        times[label] = dt
        print(f"{label:>24} {dt:>12.2f} {report['team_ate_rmse_m']:>13.3f}")
    print(f"   centralized / clsf runtime: {times['centralized'] / times['clsf']:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="smaller maps, no MRCLAM")
    args = parser.parse_args()
    sizes = [100, 500] if args.quick else [100, 500, 2000]
    bench_fusion(sizes)
    bench_local(sizes)
    if not args.quick:
        bench_mrclam()


if __name__ == "__main__":
    main()
