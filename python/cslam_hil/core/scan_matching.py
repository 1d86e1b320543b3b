"""2D scan matching and keyframe selection from the C++ core (``scan_matching.h``).

Points are ``(N, 2)`` float64 rows in metres; poses ``(x_m, y_m, theta_rad)`` of the scan's
frame in the map's frame. Information matrices are in the pose graph's tangent order
``(v_x, v_y, omega)`` for the right perturbation ``T Exp(d)``, so a match's information is
directly the information of the graph edge it becomes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil import _core

__all__ = [
    "CorrelativeOptions",
    "CorrelativeResult",
    "IcpOptions",
    "KeyframeOptions",
    "KeyframeSelector",
    "NormalOptions",
    "PointMap",
    "ScanMatch",
    "correlative_search",
    "match_scan",
    "point_to_line_residuals",
    "scan_normals",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _points(value: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.ascontiguousarray(np.asarray(value, dtype=np.float64))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    return arr


def _pose(value: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have 3 entries (x_m, y_m, theta_rad), got {arr.shape}")
    return arr


def _copy_fields(src: Any, dst: Any) -> None:
    """Copies a mirror dataclass into its C++ struct field by field, then validates it."""
    for name in src.__dataclass_fields__:
        setattr(dst, name, getattr(src, name))
    dst.validate()


@dataclass(frozen=True)
class KeyframeOptions:
    """Mirrors ``cslam::KeyframeOptions``: a new keyframe after this travel, turn or time."""

    min_distance_m: float = 0.3
    min_rotation_rad: float = 0.2
    max_interval_s: float = 10.0

    def to_core(self) -> _core.KeyframeOptions:
        o = _core.KeyframeOptions()
        _copy_fields(self, o)
        return o

    def validate(self) -> None:
        self.to_core()


class KeyframeSelector:
    """Says which scans become keyframes (the first always does)."""

    def __init__(self, options: KeyframeOptions | None = None) -> None:
        self._s = _core.KeyframeSelector((options or KeyframeOptions()).to_core())

    def offer(self, pose: npt.ArrayLike, t_s: float) -> bool:
        return bool(self._s.offer(_pose(pose, "pose"), float(t_s)))

    @property
    def num_keyframes(self) -> int:
        return int(self._s.num_keyframes)


@dataclass(frozen=True)
class NormalOptions:
    """Mirrors ``cslam::NormalOptions`` (normals fitted along the scan)."""

    half_window: int = 8  # beams looked at on each side
    max_neighbour_m: float = 0.25  # neighbours within this of the point are fitted
    max_line_rms_m: float = 0.03  # no normal where the neighbourhood is not a line

    def to_core(self) -> _core.NormalOptions:
        o = _core.NormalOptions()
        _copy_fields(self, o)
        return o

    def validate(self) -> None:
        self.to_core()


@dataclass(frozen=True)
class IcpOptions:
    """Mirrors ``cslam::IcpOptions`` (point-to-line ICP on Ceres with a Huber loss)."""

    max_rounds: int = 30  # association + solve rounds
    solver_iterations: int = 5  # Ceres iterations per round
    max_correspondence_m: float = 0.5  # first round's association radius
    min_correspondence_m: float = 0.15  # the radius shrinks to this
    huber_m: float = 0.05  # Huber width of the point-to-line residual
    min_sigma_m: float = 0.01  # floor of the residual sigma for the information
    correlated_points: float = 8.0  # the information is divided by this (shared normals)
    inlier_m: float = 0.1  # inlier residual bound (fitness)
    min_correspondences: int = 30  # fewer: no match
    convergence_m: float = 1e-4  # a round moving less than this ...
    convergence_rad: float = 1e-5  # ... and turning less than this ends the match

    def to_core(self) -> _core.IcpOptions:
        o = _core.IcpOptions()
        _copy_fields(self, o)
        return o

    def validate(self) -> None:
        self.to_core()


@dataclass(frozen=True)
class CorrelativeOptions:
    """Mirrors ``cslam::CorrelativeOptions`` (exact branch-and-bound window search)."""

    window_xy_m: float = 2.0  # +- window in x and y around the guess
    window_theta_rad: float = 0.4  # +- window in heading
    resolution_m: float = 0.1  # fine grid cell (ICP refines below it)
    coarse_factor: int = 4  # coarse cells in fine cells
    theta_step_rad: float = 0.01  # 0: resolution / max scan range
    sigma_m: float = 0.1  # likelihood kernel width
    distinct_m: float = 0.5  # a second hypothesis is this far in position ...
    distinct_rad: float = 0.2  # ... or in heading from the best
    second_ratio: float = 0.85  # second hypotheses above this x best are reported
    max_points: int = 200  # the scan is thinned to this many points

    def to_core(self) -> _core.CorrelativeOptions:
        o = _core.CorrelativeOptions()
        _copy_fields(self, o)
        return o

    def validate(self) -> None:
        self.to_core()


@dataclass(frozen=True)
class ScanMatch:
    ok: bool  # False: too few correspondences (pose is the guess)
    reason: str
    pose: FloatArray  # (3,) the scan's frame in the map frame
    information: FloatArray  # (3, 3) right-perturbation tangent
    correspondences: int
    inliers: int
    fitness: float  # inliers / scan points
    rms_m: float  # RMS point-to-line residual of the inliers
    sigma_m: float  # residual sigma behind the information
    rounds: int


@dataclass(frozen=True)
class CorrelativeResult:
    pose: FloatArray  # (3,) best pose on the fine grid
    score: float  # mean likelihood of the scan points there, in [0, 1]
    second_score: float  # best distinct hypothesis (0: none above second_ratio x score)
    second_pose: FloatArray
    evaluated: int


class PointMap:
    """Reference points with unit normals, hashed for nearest-neighbour association."""

    def __init__(self, points: npt.ArrayLike, normals: npt.ArrayLike, cell_m: float = 0.5):
        self._m = _core.PointMap(_points(points, "points"), _points(normals, "normals"), cell_m)

    def __len__(self) -> int:
        return len(self._m)

    def nearest(self, p: npt.ArrayLike, max_distance_m: float) -> int:
        """Index of the nearest point within ``max_distance_m`` of ``p``, or -1."""
        return int(self._m.nearest(np.asarray(p, dtype=np.float64), float(max_distance_m)))


def scan_normals(
    points: npt.ArrayLike, options: NormalOptions | None = None
) -> tuple[FloatArray, BoolArray]:
    """Unit normals ``(N, 2)`` of an ordered scan (beam order) and where they are valid."""
    n, v = _core.scan_normals(_points(points, "points"), (options or NormalOptions()).to_core())
    return np.asarray(n, dtype=np.float64), np.asarray(v, dtype=np.bool_)


def match_scan(
    point_map: PointMap,
    scan: npt.ArrayLike,
    guess: npt.ArrayLike,
    options: IcpOptions | None = None,
    prior: npt.ArrayLike | None = None,
    prior_information: npt.ArrayLike | None = None,
) -> ScanMatch:
    """Point-to-line ICP of ``scan`` against ``point_map`` from ``guess`` (GIL released).

    With ``prior_information`` (3, 3), the prior ``prior`` (default: the guess) is part of
    the objective and of the information of the result.
    """
    g = _pose(guess, "guess")
    p = g if prior is None else _pose(prior, "prior")
    info = np.zeros((3, 3)) if prior_information is None else np.asarray(prior_information)
    m = _core.match_scan(
        point_map._m,
        _points(scan, "scan"),
        g,
        (options or IcpOptions()).to_core(),
        p,
        np.asarray(info, dtype=np.float64),
    )
    return ScanMatch(
        ok=bool(m.ok),
        reason=str(m.reason),
        pose=np.asarray(m.pose, dtype=np.float64),
        information=np.asarray(m.information, dtype=np.float64),
        correspondences=int(m.correspondences),
        inliers=int(m.inliers),
        fitness=float(m.fitness),
        rms_m=float(m.rms_m),
        sigma_m=float(m.sigma_m),
        rounds=int(m.rounds),
    )


def point_to_line_residuals(
    scan: npt.ArrayLike, targets: npt.ArrayLike, normals: npt.ArrayLike, pose: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Residuals ``(N,)`` and right-perturbation Jacobians ``(N, 3)`` of paired points."""
    r, J = _core.point_to_line_residuals(
        _points(scan, "scan"),
        _points(targets, "targets"),
        _points(normals, "normals"),
        _pose(pose, "pose"),
    )
    return np.asarray(r, dtype=np.float64), np.asarray(J, dtype=np.float64)


def correlative_search(
    map_points: npt.ArrayLike,
    scan: npt.ArrayLike,
    guess: npt.ArrayLike,
    options: CorrelativeOptions | None = None,
) -> CorrelativeResult:
    """Best pose of ``scan`` on ``map_points`` in a window around ``guess`` (GIL released)."""
    c = _core.correlative_search(
        _points(map_points, "map_points"),
        _points(scan, "scan"),
        _pose(guess, "guess"),
        (options or CorrelativeOptions()).to_core(),
    )
    return CorrelativeResult(
        pose=np.asarray(c.pose, dtype=np.float64),
        score=float(c.score),
        second_score=float(c.second_score),
        second_pose=np.asarray(c.second_pose, dtype=np.float64),
        evaluated=int(c.evaluated),
    )
