"""How one batch pose-graph solve scales: time and peak memory against graph size on
synthetic 2D and 3D grid graphs, the speed-up of 2 threads (Ceres' Jacobians and CHOLMOD's
OpenMP loops, OpenBLAS), and the incremental optimizer's p99 per insertion.

    .venv/bin/python bench/bench_pgo_scaling.py [--sizes 10000 100000 ...] [--dims 2 3]
                                                [--layers 4] [--incremental-max N]

Graphs: a lawn-mower walk over a square grid (2D), or over a stack of square grid layers
(3D: ``--layers L`` a survey at L depths, 4 by default, whose separators grow like a 2D
grid's; ``--layers 0`` a cube, as many layers as rows, whose separators grow like
n^(2/3)), one node per cell, an odometry edge between consecutive nodes and a loop closure
from each node to its neighbour in the previous row (and, in 3D, in the layer below):
every node has 2 (2D) or 3 (3D) edges, like a survey pattern. Measurements are the true
relative poses with Gaussian noise (0.02 m, 0.002 rad, seeded); the start chains the noisy
odometry, so the solver has the drift of a real run to remove. Each (size, dimension) is
solved in its own process, so the peak resident memory
(ru_maxrss) is that solve's (graph, Ceres problem, factor) plus the interpreter's ~60 MB.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "2")  # the threads of a 2-thread solve (capped by it)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "2")

import argparse
import json
import math
import resource
import subprocess
import sys
import time

import numpy as np

from cslam_hil.core import IncrementalOptions, IncrementalPoseGraph, PoseGraph, PoseGraphOptions

SIGMA_T = 0.02
SIGMA_R = 0.002


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions x y z w of rotations about z."""
    out = np.zeros((yaw.size, 4))
    out[:, 2] = np.sin(yaw / 2)
    out[:, 3] = np.cos(yaw / 2)
    return out


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def _qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotates rows of v by the unit quaternions q."""
    u = q[:, :3]
    w = q[:, 3:4]
    t = 2 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _qinv(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _chain3(dt: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Poses (N, 7) from chaining N-1 relative poses from the identity (plain floats: a
    million steps in seconds, where per-row numpy calls take minutes)."""
    out = [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)]
    tx = ty = tz = qx = qy = qz = 0.0
    qw = 1.0
    for (dx, dy, dz), (bx, by, bz, bw) in zip(dt.tolist(), dq.tolist(), strict=True):
        # t += R(q) d, with R(q) d = d + 2 w (u x d) + 2 u x (u x d)
        cx, cy, cz = qy * dz - qz * dy, qz * dx - qx * dz, qx * dy - qy * dx
        tx += dx + 2 * (qw * cx + qy * cz - qz * cy)
        ty += dy + 2 * (qw * cy + qz * cx - qx * cz)
        tz += dz + 2 * (qw * cz + qx * cy - qy * cx)
        qx, qy, qz, qw = (
            qw * bx + qx * bw + qy * bz - qz * by,
            qw * by - qx * bz + qy * bw + qz * bx,
            qw * bz + qx * by - qy * bx + qz * bw,
            qw * bw - qx * bx - qy * by - qz * bz,
        )
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
        out.append((tx, ty, tz, qx, qy, qz, qw))
    return np.asarray(out)


def grid(n: int, dim: int, layers: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cells (N, 3) integer coordinates in walk order, edge from-ids, edge to-ids)."""
    if dim == 2:
        side, layers = math.ceil(math.sqrt(n)), 1
    elif layers <= 0:  # a cube
        side = math.ceil(n ** (1 / 3))
        side += side**3 < n
        layers = side
    else:
        side = math.ceil(math.sqrt(n / layers))
    cells = []
    for layer in range(layers):
        for row in range(side):
            cols = range(side) if (row + layer * side) % 2 == 0 else range(side - 1, -1, -1)
            cells.extend((c, row, layer) for c in cols)
    xyz = np.asarray(cells[:n], dtype=np.int64)
    index = {tuple(c): k for k, c in enumerate(xyz.tolist())}
    frm, to = list(range(n - 1)), list(range(1, n))
    for k, (c, r, layer) in enumerate(xyz.tolist()):
        for nb in ((c, r - 1, layer), (c, r, layer - 1)):
            j = index.get(nb)
            if j is not None and j < k - 1:
                frm.append(j)
                to.append(k)
    return xyz, np.asarray(frm), np.asarray(to)


def make_graph(
    n: int, dim: int, layers: int = 0, seed: int = 7
) -> tuple[PoseGraph, np.ndarray, np.ndarray]:
    """The graph (nodes at the odometry start) and its (from, to) edge arrays."""
    rng = np.random.default_rng(seed)
    xyz, frm, to = grid(n, dim, layers)
    yaw = rng.uniform(-np.pi, np.pi, n)  # headings do not matter to a pose graph's shape
    t = xyz.astype(float) * np.array([1.0, 1.0, 1.0])
    m = frm.size
    if dim == 2:
        c, s = np.cos(yaw[frm]), np.sin(yaw[frm])
        d = t[to, :2] - t[frm, :2]
        z = np.stack(
            [c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], yaw[to] - yaw[frm]], axis=1
        )
        z += rng.normal(0, 1, (m, 3)) * [SIGMA_T, SIGMA_T, SIGMA_R]
        z[:, 2] = (z[:, 2] + np.pi) % (2 * np.pi) - np.pi
        info = np.diag([SIGMA_T**-2, SIGMA_T**-2, SIGMA_R**-2])
        start = np.zeros((n, 3))
        for k in range(1, n):  # odometry edges are the first n-1
            a, dz = start[k - 1], z[k - 1]
            ca, sa = math.cos(a[2]), math.sin(a[2])
            start[k] = [
                a[0] + ca * dz[0] - sa * dz[1],
                a[1] + sa * dz[0] + ca * dz[1],
                (a[2] + dz[2] + math.pi) % (2 * math.pi) - math.pi,
            ]
    else:
        q = _yaw_quat(yaw)
        qi = _qinv(q[frm])
        dt = _qrot(qi, t[to] - t[frm]) + rng.normal(0, SIGMA_T, (m, 3))
        dq = _qmul(qi, q[to])
        half = rng.normal(0, SIGMA_R, (m, 3)) / 2  # small rotation noise, right-multiplied
        noise = np.concatenate([half, np.sqrt(1 - (half**2).sum(1, keepdims=True))], axis=1)
        dq = _qmul(dq, noise)
        z = np.concatenate([dt, dq], axis=1)
        info = np.diag([SIGMA_T**-2] * 3 + [SIGMA_R**-2] * 3)
        start = _chain3(dt[: n - 1], dq[: n - 1])
    graph = PoseGraph(dim)
    graph.add_nodes(np.arange(n), start)
    # In chunks: one (M, D, D) copy of the information for a million edges would be ~1 GB of
    # the peak memory that is not the solver's.
    chunk = 100_000
    for a in range(0, m, chunk):
        graph.add_edges(frm[a : a + chunk], to[a : a + chunk], z[a : a + chunk], info)
    return graph, frm, z


def solve_one(n: int, dim: int, layers: int, threads_list: tuple[int, ...]) -> dict[str, float]:
    """Runs in a child process: build, solve with each thread count; peak RSS."""
    t0 = time.perf_counter()
    graph, _, _ = make_graph(n, dim, layers)
    build = time.perf_counter() - t0
    start = graph.poses()
    out: dict[str, float] = {"build_s": build, "nodes": n, "edges": graph.num_edges}
    out["build_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    for threads in threads_list:
        graph.set_poses(start)
        c0 = time.process_time()
        s = graph.optimize(PoseGraphOptions(num_threads=threads, max_iterations=100))
        out[f"t{threads}_s"] = s.solve_seconds
        out[f"t{threads}_cpu_s"] = time.process_time() - c0
        out[f"t{threads}_it"] = s.iterations
        out[f"t{threads}_err"] = s.final_error
        out[f"t{threads}_linear_s"] = s.profile.linear_solver_seconds
        out["initial_err"] = s.initial_error
        out["ordering"] = s.profile.ordering  # type: ignore[assignment]
        out["factor_nnz"] = s.profile.factor_nonzeros
        out[f"t{threads}_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def incremental_p99(n: int, dim: int, layers: int) -> dict[str, float]:
    """Streams the grid graph node by node into the incremental optimizer."""
    graph, frm, z = make_graph(n, dim, layers)
    edges = graph.edges()
    to = edges.to_ids
    by_node: dict[int, list[int]] = {}
    for k, j in enumerate(to.tolist()):
        by_node.setdefault(int(j), []).append(k)
    inc = IncrementalPoseGraph(dim, IncrementalOptions())
    poses = graph.poses()
    inc.add_node(0, poses[0])
    times = []
    for j in range(1, n):
        t0 = time.perf_counter()
        inc.add_node(j, poses[j])
        for k in by_node.get(j, []):
            inc.add_edge(int(frm[k]), j, z[k], edges.information[k])
        inc.update()
        times.append(time.perf_counter() - t0)
    arr = np.asarray(times)
    return {
        "total_s": float(arr.sum()),
        "p50_ms": float(np.percentile(arr, 50) * 1e3),
        "p99_ms": float(np.percentile(arr, 99) * 1e3),
        "max_ms": float(arr.max() * 1e3),
    }


def child(
    n: int, dim: int, layers: int, what: str, threads: tuple[int, ...] = (1, 2)
) -> dict[str, float]:
    cmd = [sys.executable, __file__, "--child", what, str(n), str(dim), str(layers)]
    cmd += [str(t) for t in threads]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", nargs="*", type=int, default=[10_000, 100_000])
    parser.add_argument("--dims", nargs="*", type=int, default=[2, 3])
    parser.add_argument(
        "--layers",
        type=int,
        default=4,
        help="3D: a survey at L depths (default 4); 0: a cube grid (at 100k nodes its"
        " factorization takes most of an hour here)",
    )
    parser.add_argument(
        "--incremental-max", type=int, default=20_000, help="largest size streamed incrementally"
    )
    parser.add_argument("--no-batch", action="store_true", help="only the incremental part")
    parser.add_argument(
        "--one-thread-only",
        action="store_true",
        help="skip the 2-thread solve (large 3D graphs: the speed-up is measured on the rest)",
    )
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        what, n, dim, layers = args.child[0], *(int(v) for v in args.child[1:4])
        threads = tuple(int(v) for v in args.child[4:]) or (1, 2)
        result = (
            solve_one(n, dim, layers, threads)
            if what == "solve"
            else incremental_p99(n, dim, layers)
        )
        print(json.dumps(result))
        return 0

    print(f"cores: {os.cpu_count()}; OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    shape = {2: "grid", 3: "cube" if args.layers <= 0 else f"{args.layers} layers"}
    if args.no_batch:
        args.sizes = [n for n in args.sizes if n <= args.incremental_max]
    print(
        f"{'shape':>9s} {'dim':>3s} {'nodes':>8s} {'edges':>8s} | {'1 thread s':>10s}"
        f" {'cpu s':>7s} {'it':>3s} {'linear s':>8s} | {'2 threads s':>11s} {'cpu s':>7s}"
        f" {'speed-up':>8s} | {'error':>12s} {'start':>10s} | {'build MB':>8s} {'peak MB':>8s}"
        f" {'nnz(L)':>8s} {'order':>6s}"
    )
    for dim in args.dims:
        for n in [] if args.no_batch else args.sizes:
            r = child(n, dim, args.layers, "solve", (1,) if args.one_thread_only else (1, 2))
            if "t2_s" not in r:
                r.update(t2_s=math.nan, t2_cpu_s=math.nan)
            print(
                f"{shape[dim]:>9s} {dim:3d} {n:8d} {int(r['edges']):8d} | {r['t1_s']:10.2f}"
                f" {r['t1_cpu_s']:7.2f} {int(r['t1_it']):3d} {r['t1_linear_s']:8.2f} |"
                f" {r['t2_s']:11.2f} {r['t2_cpu_s']:7.2f} {r['t1_s'] / r['t2_s']:8.2f} |"
                f" {r['t1_err']:12.6g} {r['initial_err']:10.3g} | {r['build_rss_mb']:8.0f}"
                f" {r['peak_rss_mb']:8.0f} {r['factor_nnz']:8.3g} {r['ordering']!s:>6s}",
                flush=True,
            )
    print()
    print(
        f"{'shape':>9s} {'incremental':>11s} {'nodes':>8s} | {'p50 ms':>8s} {'p99 ms':>8s}"
        f" {'max ms':>8s} {'total s':>8s}"
    )
    for dim in args.dims:
        for n in args.sizes:
            if n > args.incremental_max:
                continue
            r = child(n, dim, args.layers, "incremental")
            print(
                f"{shape[dim]:>9s} {dim:10d}D {n:8d} | {r['p50_ms']:8.2f} {r['p99_ms']:8.2f}"
                f" {r['max_ms']:8.1f} {r['total_s']:8.1f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
