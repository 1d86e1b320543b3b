"""What ``cslam-hil graph-slam`` writes from a :class:`GraphSlamResult`.

- ``trajectory.tum``: the optimized robot pose of every keyframe (TUM: ``t x y z qx qy qz
  qw``); ``trajectory_scans.tum``: one pose per scan of the log, each placed from the
  keyframes before and after it by odometry (see :func:`scan_poses`), the trajectory a
  relations file quoting arbitrary scan times is evaluated on;
- ``graph.g2o``: the final graph (active edges; loops tagged as closures in the core);
- ``map.png``: a log-odds occupancy grid ray-cast from each keyframe's scan at its
  optimized pose (:func:`occupancy_grid`), y up, occupied black, free white, unknown grey;
- ``closures.csv``: every closure attempt (keyframes, transform, inliers, accepted or why
  not);
- ``summary.json``: keyframes, closures accepted and rejected, runtime, real-time factor.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis.export import write_tum_poses
from cslam_hil.core import se2
from cslam_hil.graphslam.result import GraphSlamResult
from cslam_hil.graphslam.sources import LaserLog

__all__ = [
    "GridOptions",
    "OccupancyGrid",
    "OutputPaths",
    "occupancy_grid",
    "reason_kind",
    "scan_poses",
    "summary",
    "write_closures_csv",
    "write_graph_g2o",
    "write_map_png",
    "write_outputs",
]

FloatArray = npt.NDArray[np.float64]


def scan_poses(result: GraphSlamResult, log: LaserLog) -> tuple[FloatArray, FloatArray]:
    """A map-frame robot pose for every record of ``log``: times ``(N,)``, poses ``(N, 3)``.

    When the pipeline tracked every scan (``record_keyframe``, ``record_offsets``), a scan's
    pose is its keyframe's optimized pose composed with the matched offset, and the scans
    before the first keyframe are left out. Otherwise a scan between keyframes k and k+1 is
    placed twice by odometry, ``x_k (+) (o_k^-1 (+)
    o)`` and ``x_{k+1} (+) (o_{k+1}^-1 (+) o)``, and the two are blended linearly in time
    (the angle along the shorter arc): the correction the graph made at each keyframe is
    spread over the interval instead of jumping at the next keyframe. Scans before the first
    or after the last keyframe hang from that keyframe alone; keyframes keep their pose.
    """
    t = np.array([r.t_s for r in log.records], dtype=np.float64)
    if result.record_offsets is not None and result.record_keyframe is not None:
        # The pipeline tracked every scan against its keyframe's local map: use the matches.
        kf = np.asarray(result.record_keyframe, dtype=np.int64)
        hung = kf >= 0
        out = np.zeros((t.size, 3))
        if hung.any():
            out[hung] = se2.compose(
                np.asarray(result.poses)[kf[hung]], np.asarray(result.record_offsets)[hung]
            )
        return t[hung], out[hung]
    odo = np.array([r.odom_pose for r in log.records], dtype=np.float64).reshape(-1, 3)
    k_t = np.asarray(result.keyframe_times_s, dtype=np.float64)
    if k_t.size == 0 or t.size == 0:
        return t, np.zeros((t.size, 3))
    k_pose = np.asarray(result.poses, dtype=np.float64)
    k_odo = np.asarray(result.odometry_poses, dtype=np.float64)
    hi = np.searchsorted(k_t, t, side="right").clip(1, max(k_t.size - 1, 1))
    lo = hi - 1
    if k_t.size == 1:
        hi = lo
    from_lo = se2.compose(k_pose[lo], se2.between(k_odo[lo], odo))
    from_hi = se2.compose(k_pose[hi], se2.between(k_odo[hi], odo))
    span = k_t[hi] - k_t[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0, (t - k_t[lo]) / span, 0.0)
    w = w.clip(0.0, 1.0)
    out = np.empty_like(from_lo)
    out[:, :2] = (1.0 - w)[:, None] * from_lo[:, :2] + w[:, None] * from_hi[:, :2]
    turn = se2.wrap_angle(from_hi[:, 2] - from_lo[:, 2])
    out[:, 2] = se2.wrap_angle(from_lo[:, 2] + w * turn)
    return t, out


# ---------------------------------------------------------------------------- g2o, CSV


def write_graph_g2o(path: Path, result: GraphSlamResult) -> tuple[int, int]:
    """The final graph as g2o SE(2) (the core's writer); returns (vertices, edges)."""
    from cslam_hil.core.pose_graph import EdgeKind, PoseGraph

    g = PoseGraph(2)
    k = result.num_keyframes
    if k:
        g.add_nodes(np.arange(k), result.poses)
        g.set_fixed(0)
    active = [e for e in result.edges if e.active]
    for kind_name, kind in (("odometry", EdgeKind.ODOMETRY), ("loop", EdgeKind.LOOP_CLOSURE)):
        es = [e for e in active if e.kind == kind_name]
        if es:
            g.add_edges(
                [e.from_kf for e in es],
                [e.to_kf for e in es],
                np.array([e.measurement for e in es], dtype=np.float64),
                np.array([e.information for e in es], dtype=np.float64),
                kind=kind,
            )
    g.write(path, "g2o")
    return g.num_nodes, g.num_edges


CLOSURE_COLUMNS = (
    "from_kf", "to_kf", "from_t_s", "to_t_s", "dx_m", "dy_m", "dtheta_rad",
    "inliers", "fitness", "source", "accepted", "reason",
)  # fmt: skip


def write_closures_csv(path: Path, result: GraphSlamResult) -> int:
    """One row per closure attempt; returns the number of rows."""
    times = np.asarray(result.keyframe_times_s, dtype=np.float64)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CLOSURE_COLUMNS)
        for c in result.closures:
            dx, dy, dth = (float(v) for v in np.asarray(c.transform).reshape(3))
            w.writerow(
                [
                    c.from_kf, c.to_kf, f"{times[c.from_kf]:.6f}", f"{times[c.to_kf]:.6f}",
                    f"{dx:.6f}", f"{dy:.6f}", f"{dth:.9f}", c.inliers, f"{c.fitness:.4f}",
                    c.source, int(c.accepted), c.reason,
                ]
            )  # fmt: skip
    return len(result.closures)


# ---------------------------------------------------------------------------- occupancy grid


@dataclass(frozen=True, slots=True)
class GridOptions:
    """Occupancy-grid mapping: log-odds per hit and per pass, clamped."""

    resolution_m: float = 0.05
    """Cell size, m."""
    log_odds_hit: float = 0.85
    """Added to a cell holding a return in a scan (p = 0.7)."""
    log_odds_miss: float = -0.1
    """Added to a cell a ray of the scan crosses without a return there (p = 0.475). Small
    beside a hit: in a corridor the rays of many scans graze a wall cell for each scan that
    returns from it, and equal weights would erase the walls (ACES at 0.05 m does)."""
    log_odds_clamp: float = 5.0
    """Cells stay within +-this, so a changed place can be re-learned."""
    max_cells: int = 40_000_000
    """A map larger than this (at the resolution) is refused: choose a coarser one."""

    def validate(self) -> None:
        if not self.resolution_m > 0.0:
            raise ValueError(f"resolution_m must be > 0, got {self.resolution_m}")
        if not (self.log_odds_hit > 0.0 and self.log_odds_miss < 0.0):
            raise ValueError("log_odds_hit must be > 0 and log_odds_miss < 0")
        if not self.log_odds_clamp > 0.0:
            raise ValueError(f"log_odds_clamp must be > 0, got {self.log_odds_clamp}")
        if self.max_cells < 1:
            raise ValueError(f"max_cells must be >= 1, got {self.max_cells}")


@dataclass(frozen=True)
class OccupancyGrid:
    """``log_odds[row, col]``: cell (row, col) spans ``origin + (col, row) * resolution``
    (row 0 at the lowest y); 0 is unknown."""

    log_odds: npt.NDArray[np.float32]
    origin_m: tuple[float, float]
    resolution_m: float

    def probability(self) -> FloatArray:
        return 1.0 - 1.0 / (1.0 + np.exp(self.log_odds.astype(np.float64)))

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, col) of a map point."""
        return (
            math.floor((y_m - self.origin_m[1]) / self.resolution_m),
            math.floor((x_m - self.origin_m[0]) / self.resolution_m),
        )


def occupancy_grid(
    result: GraphSlamResult,
    laser_origins_m: FloatArray | None = None,
    options: GridOptions | None = None,
) -> OccupancyGrid:
    """Ray-cast every keyframe's returns from its optimized pose.

    ``laser_origins_m`` ``(K, 2)`` is where each keyframe's rays start, in the robot frame
    (the laser's mount; default the robot origin). Along each ray the cells are sampled at a
    half cell; within one scan a cell is updated once, as a hit if any return of the scan
    falls in it, else as a miss if a ray crosses it, so that the many rays near the scanner
    do not count as many observations.
    """
    opts = options if options is not None else GridOptions()
    opts.validate()
    res = opts.resolution_m
    k = result.num_keyframes
    origins = np.zeros((k, 2)) if laser_origins_m is None else np.asarray(laser_origins_m)
    if origins.shape != (k, 2):
        raise ValueError(f"laser_origins_m must have shape ({k}, 2), got {origins.shape}")
    poses = np.asarray(result.poses, dtype=np.float64).reshape(-1, 3)
    world: list[tuple[FloatArray, FloatArray]] = []  # (ray start (2,), ends (N, 2))
    for i in range(k):
        c, s = math.cos(poses[i, 2]), math.sin(poses[i, 2])
        rot = np.array([[c, -s], [s, c]])
        pts = np.asarray(result.keyframe_points[i], dtype=np.float64).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        world.append((poses[i, :2] + rot @ origins[i], poses[i, :2] + pts @ rot.T))
    every = [start[None] for start, _ in world] + [ends for _, ends in world]
    allpts = np.concatenate(every) if every else np.zeros((0, 2))
    if allpts.shape[0] == 0:
        return OccupancyGrid(np.zeros((1, 1), dtype=np.float32), (0.0, 0.0), res)
    lo = np.floor(allpts.min(axis=0) / res) * res - 2 * res
    hi = allpts.max(axis=0) + 2 * res
    cols, rows = (np.ceil((hi - lo) / res).astype(int) + 1).tolist()
    if rows * cols > opts.max_cells:
        raise ValueError(
            f"the map would have {rows} x {cols} cells at {res} m (max_cells "
            f"{opts.max_cells}): choose a coarser resolution"
        )
    grid = np.zeros(rows * cols, dtype=np.float32)
    crossed = np.zeros(rows * cols, dtype=bool)  # scratch: cells one scan's rays cross
    step = 0.5 * res
    for start, ends in world:
        if ends.shape[0] == 0:
            continue
        d = ends - start
        length = np.hypot(d[:, 0], d[:, 1])
        n = np.floor(length / step).astype(np.int64)
        ray = np.repeat(np.arange(ends.shape[0]), n)
        # Sample j of a ray at j * step from the start: the offsets of each ray's run.
        first = np.cumsum(n) - n
        j = np.arange(ray.size) - np.repeat(first, n)
        frac = (j * step) / np.where(length > 0, length, 1.0)[ray]
        free = _cells(start + d[ray] * frac[:, None], lo, res, cols)
        hit = _cells(ends, lo, res, cols)
        # Fancy-index += adds once per distinct cell: one update per scan, as wanted. A cell
        # holding a return is a hit only: its miss is taken back.
        crossed[free] = True
        grid[free] += opts.log_odds_miss
        grid[hit] += opts.log_odds_hit - opts.log_odds_miss * crossed[hit]
        crossed[free] = False
        touched = np.concatenate([free, hit])
        grid[touched] = np.clip(grid[touched], -opts.log_odds_clamp, opts.log_odds_clamp)
    return OccupancyGrid(grid.reshape(rows, cols), (float(lo[0]), float(lo[1])), res)


def _cells(xy: FloatArray, lo: FloatArray, res: float, cols: int) -> npt.NDArray[np.int64]:
    ij = np.floor((xy - lo) / res).astype(np.int64)
    return ij[:, 1] * cols + ij[:, 0]


# Occupied as ROS's map_saver reads it (p >= 0.65); free wherever the misses outweigh the
# hits (with small misses a cell seen free a few times must show so); unknown otherwise.
OCCUPIED_P = 0.65


def write_map_png(path: Path, grid: OccupancyGrid) -> None:
    """Occupied (``OCCUPIED_P``) black, free (net misses) white, unknown grey; +y up, one
    pixel a cell."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import image

    p = grid.probability()
    shade = np.full(p.shape, 0.5)
    shade[p >= OCCUPIED_P] = 0.0
    shade[grid.log_odds < 0.0] = 1.0
    image.imsave(str(path), shade, cmap="gray", vmin=0.0, vmax=1.0, origin="lower")


# ---------------------------------------------------------------------------- summary


def reason_kind(reason: str) -> str:
    """A rejection reason without its figures (``"fitness 0.41 < 0.55"`` -> ``"fitness"``),
    to count rejections by kind; the closures CSV keeps the whole text."""
    kind = re.split(r"[:\d<>=]", reason, maxsplit=1)[0].strip()
    return kind or reason


def summary(result: GraphSlamResult, log: LaserLog) -> dict[str, Any]:
    """The run in figures, JSON-ready (non-finite numbers as null)."""
    rejected = Counter(reason_kind(c.reason) for c in result.closures if not c.accepted)
    kinds = Counter(e.kind for e in result.edges if e.active)
    doc: dict[str, Any] = {
        "log": str(log.source),
        "format": log.format,
        "records": len(log.records),
        "line_issues": len(log.issues),
        "log_duration_s": _finite(result.log_duration_s),
        "keyframes": result.num_keyframes,
        "edges": dict(sorted(kinds.items())),
        "edges_switched_off": sum(1 for e in result.edges if not e.active),
        "closures_attempted": len(result.closures),
        "closures_accepted": len(result.accepted_closures),
        "closures_rejected": sum(rejected.values()),
        "closures_rejected_by_reason": dict(sorted(rejected.items())),
        "runtime_s": _finite(result.runtime_s),
        "real_time_factor": _finite(result.real_time_factor),
        "stats": {k: _finite(v) for k, v in sorted(result.stats.items())},
    }
    return doc


def _finite(value: float) -> float | None:
    """JSON has no NaN or infinity: null instead."""
    v = float(value)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class OutputPaths:
    trajectory: Path
    trajectory_scans: Path
    graph: Path
    map_png: Path
    closures: Path
    summary: Path

    def files(self) -> dict[str, Path]:
        return {
            "trajectory": self.trajectory,
            "trajectory_scans": self.trajectory_scans,
            "graph": self.graph,
            "map": self.map_png,
            "closures": self.closures,
            "summary": self.summary,
        }


def write_outputs(
    out_dir: Path,
    result: GraphSlamResult,
    log: LaserLog,
    grid_options: GridOptions | None = None,
) -> tuple[OutputPaths, dict[str, Any]]:
    """Write every output into ``out_dir`` (created); returns the paths and the summary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = OutputPaths(
        trajectory=out_dir / "trajectory.tum",
        trajectory_scans=out_dir / "trajectory_scans.tum",
        graph=out_dir / "graph.g2o",
        map_png=out_dir / "map.png",
        closures=out_dir / "closures.csv",
        summary=out_dir / "summary.json",
    )
    write_tum_poses(paths.trajectory, result.keyframe_times_s, result.poses)
    write_tum_poses(paths.trajectory_scans, *scan_poses(result, log))
    write_graph_g2o(paths.graph, result)
    write_closures_csv(paths.closures, result)
    idx = np.asarray(result.keyframe_record_index, dtype=np.int64)
    origins = np.array([log.records[int(i)].laser_offset[:2] for i in idx]).reshape(-1, 2)
    grid = occupancy_grid(result, origins, grid_options)
    write_map_png(paths.map_png, grid)
    doc = summary(result, log)
    doc["map"] = {
        "resolution_m": grid.resolution_m,
        "origin_m": list(grid.origin_m),
        "cells": list(grid.log_odds.shape),
    }
    doc["outputs"] = {k: p.name for k, p in paths.files().items()}
    paths.summary.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return paths, doc
