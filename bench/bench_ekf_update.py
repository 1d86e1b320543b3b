"""Time per EKF-SLAM range-bearing update against numpy and the memory-bandwidth bound.

For m = 50, 100, 200, 400 point features (state size n = 3 + 2m) this measures, in the same
run and on the same covariance:

- ``core``: one known-id range-bearing update through ``cslam_hil.core.EkfSlam`` (the
  wrapper included): the 5-column sparse P H^T and the symmetric rank-2 downdate of the lower
  triangle that ``cpp/src/ekf_slam.cc`` implements.
- ``numpy``: the same sparse update written with numpy (gather the 5 columns, 2x2 Cholesky,
  ``P -= W W^T`` on the full matrix, as a numpy user would write it).
- ``bound``: the memory-bandwidth bound of one pass over the covariance's lower triangle,
  measured with the C++ streaming kernels ``EkfSlam.stream_read_write_pass`` (reads and
  rewrites every stored lower-triangle entry once: the traffic an in-place update cannot
  avoid) and ``stream_read_pass`` (reads only), called through the same wrapper so that the
  Python call overhead is included in both sides of the ratio.

- ``c++``: the same updates timed one by one inside C++ (``time_known_updates`` on the core
  object), i.e. without the Python wrapper's per-call overhead (~8-20 us here).

Each figure is the minimum over rounds of the median of a batch of calls, the four kinds of
call taking turns within each round (the machine is shared; the minimum of medians is the
least disturbed estimate, and taking turns exposes all four to the same load). numpy runs
with one BLAS thread, like the core. Targets at m = 400:
core >= 2.5x faster than numpy, and core within 1.2x of the read+write bound.

Run: ``.venv/bin/python bench/bench_ekf_update.py`` (add ``--quick`` for a short run).
"""

from __future__ import annotations

import os

# One BLAS thread, set before numpy loads: the core's update is single-threaded, and on this
# shared 2-core machine OpenBLAS's threads mostly fight each other (m = 400 ran 12x slower
# with them). Both sides of every ratio then use one core.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from cslam_hil import core

FloatArray = npt.NDArray[np.float64]


def random_covariance(n: int, rng: np.random.Generator) -> FloatArray:
    a = rng.standard_normal((n, n))
    return a @ a.T / n * 0.01 + 0.001 * np.eye(n)


def make_state(m: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    angles = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False)
    feats = np.c_[8.0 * np.cos(angles), 8.0 * np.sin(angles)] + 0.5 * rng.standard_normal((m, 2))
    x = np.r_[0.0, 0.0, 0.1, feats.reshape(-1)]
    return x, random_covariance(x.size, rng)


class NumpyEkf:
    """The same sparse range-bearing update, in numpy, on a full symmetric covariance."""

    def __init__(self, x: FloatArray, P: FloatArray) -> None:
        self.x = x.copy()
        self.P = P.copy()

    def update(self, k: int, z: FloatArray, R: FloatArray) -> float:
        x, P = self.x, self.P
        f = 3 + 2 * k
        dx, dy = x[f] - x[0], x[f + 1] - x[1]
        q = dx * dx + dy * dy
        rho = np.sqrt(q)
        zhat = np.array([rho, np.arctan2(dy, dx) - x[2]])
        Hm = np.array([[dx / rho, dy / rho], [-dy / q, dx / q]])
        H = np.hstack([-Hm, np.array([[0.0], [-1.0]]), Hm])  # columns 0, 1, 2, f, f+1
        idx = np.array([0, 1, 2, f, f + 1])
        nu = z - zhat
        nu[1] = (nu[1] + np.pi) % (2 * np.pi) - np.pi
        PHt = P[:, idx] @ H.T
        S = H @ PHt[idx] + R
        L = np.linalg.cholesky(S)
        Linv = np.linalg.inv(L)
        y = Linv @ nu
        W = PHt @ Linv.T
        x += W @ y
        P -= W @ W.T
        return float(y @ y)


def median_call_s(fn: Callable[[], object], calls: int) -> float:
    samples = []
    for _ in range(calls):
        t0 = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - t0)
    return statistics.median(samples) * 1e-9


def time_interleaved(fns: list[tuple[Callable[[], object], int]], rounds: int) -> list[float]:
    """Per function, the minimum over rounds of the median per-call time, in seconds. The
    functions take turns within each round so that they see the same machine load."""
    best = [float("inf")] * len(fns)
    for _ in range(rounds):
        for i, (fn, calls) in enumerate(fns):
            best[i] = min(best[i], median_call_s(fn, calls))
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer calls per size")
    args = parser.parse_args(argv)
    calls, rounds = (50, 3) if args.quick else (200, 7)

    rng = np.random.default_rng(1)
    R = np.diag([0.1**2, 0.01**2])
    options = core.EkfSlamOptions(
        association="known",
        individual_gate_probability=1.0 - 1e-12,
        new_feature_gate_probability=1.0 - 1e-12,
    )
    rows = []
    for m in (50, 100, 200, 400):
        x, P = make_state(m, rng)
        n = x.size
        ekf = core.EkfSlam(options)
        ekf.set_state(x, P, np.arange(m))
        ref = NumpyEkf(x, P)
        # The same observation sequence for both; check they agree before timing.
        z_all = np.c_[8.0 + 0.05 * rng.standard_normal(m), 0.02 * rng.standard_normal(m)]
        bearings = np.arctan2(x[4::2] - x[1], x[3::2] - x[0]) - x[2]
        z_all[:, 1] += bearings
        for k in range(3):
            nis_core = ekf.update_range_bearing(z_all[k : k + 1], [k], R)[0].nis
            nis_np = ref.update(k, z_all[k].copy(), R)
            assert abs(nis_core - nis_np) < 1e-8 * max(1.0, nis_np), (nis_core, nis_np)
        assert np.allclose(ekf.covariance, ref.P, atol=1e-12), "core and numpy disagree"
        assert np.allclose(ekf.state, ref.x, atol=1e-12)

        counter = {"k": 0}

        def core_update(
            ekf: core.EkfSlam = ekf,
            m: int = m,
            z_all: FloatArray = z_all,
            counter: dict[str, int] = counter,
        ) -> None:
            k = counter["k"] = (counter["k"] + 1) % m
            ekf.update_range_bearing(z_all[k : k + 1], [k], R)

        def numpy_update(
            ref: NumpyEkf = ref,
            m: int = m,
            z_all: FloatArray = z_all,
            counter: dict[str, int] = counter,
        ) -> None:
            k = counter["k"] = (counter["k"] + 1) % m
            ref.update(k, z_all[k].copy(), R)

        t_core, t_numpy, t_rw, t_read = time_interleaved(
            [
                (core_update, calls),
                (numpy_update, max(calls // 4, 10)),
                (ekf.stream_read_write_pass, calls),
                (ekf.stream_read_pass, calls),
            ],
            rounds,
        )
        # The same updates timed one by one inside C++ (no Python between them).
        ks = np.arange(calls) % m
        t_cxx = min(
            statistics.median(ekf._filter.time_known_updates(z_all[ks], ks.tolist(), R))
            for _ in range(rounds)
        )
        tri_mb = n * (n + 1) / 2 * 8 / 1e6
        rows.append((m, n, tri_mb, t_core, t_cxx, t_numpy, t_rw, t_read))

    print("EKF-SLAM range-bearing update, one known-id observation (times per update, us)")
    print(
        "bound = C++ pass over the stored lower triangle through the same wrapper: "
        "rw = read+write in place, r = read only"
    )
    print("core = through the Python wrapper; c++ = the same update timed inside C++")
    header = (
        f"{'m':>5} {'n':>5} {'tri MB':>7} {'core':>8} {'c++':>8} {'numpy':>8} {'bound rw':>9} "
        f"{'bound r':>8} {'numpy/core':>11} {'core/rw':>8} {'c++/rw':>7} {'core/r':>7} "
        f"{'GB/s rw':>8}"
    )
    print(header)
    for m, n, tri_mb, t_core, t_cxx, t_numpy, t_rw, t_read in rows:
        print(
            f"{m:>5} {n:>5} {tri_mb:>7.2f} {t_core * 1e6:>8.1f} {t_cxx * 1e6:>8.1f} "
            f"{t_numpy * 1e6:>8.1f} {t_rw * 1e6:>9.1f} {t_read * 1e6:>8.1f} "
            f"{t_numpy / t_core:>11.2f} {t_core / t_rw:>8.2f} {t_cxx / t_rw:>7.2f} "
            f"{t_core / t_read:>7.2f} {2 * tri_mb / 1e3 / t_rw:>8.1f}"
        )
    m, n, tri_mb, t_core, t_cxx, t_numpy, t_rw, t_read = rows[-1]
    print(
        f"target m=400: numpy/core >= 2.5 -> {t_numpy / t_core:.2f}; "
        f"core/bound(rw) <= 1.2 -> {t_core / t_rw:.2f} (inside C++: {t_cxx / t_rw:.2f})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
