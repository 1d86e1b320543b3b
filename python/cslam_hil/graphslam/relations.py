"""The SLAM accuracy metric of Kümmerle et al. (2009), "On measuring the accuracy of SLAM
algorithms", Autonomous Robots 27(4): errors of relative motions, not of absolute poses.

A relation ``(t1, t2, dx, dy, dz, droll, dpitch, dyaw)`` is the reference motion
``delta*_12`` of the robot from its pose at ``t1`` to its pose at ``t2``, expressed in the
frame of the pose at ``t1`` (the Freiburg benchmark's ``.relations`` files). The estimate's
motion is ``delta_12 = x_1^-1 (+) x_2`` and the error the residual motion
``e = delta*_12^-1 (+) delta_12`` (the paper's ``delta_12 (-) delta*_12``). The paper's
metric is ``1/N sum trans(e)^2 + rot(e)^2``; its tables give the translational and the
rotational parts apart, as mean and standard deviation of the absolute errors (and of the
squared ones). Here:

- translational error ``|trans(e)|`` = ``|t_12 - t*_12|``, the norm of the translation
  difference, both in the frame at ``t1`` (the rotation ``R*^T`` composing with ``delta*^-1``
  applies does not change the norm);
- rotational error ``|rot(e)|`` = ``|wrap(yaw_12 - yaw*_12)|``.

The metric is planar: ``dz``, ``droll`` and ``dpitch`` are read and ignored. Standard
deviations are the population ones (divided by N), with the means over the matched
relations. Poses are matched to relation times by the nearest estimate within a tolerance;
a relation with either end unmatched is left out and counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis.export import read_number_table

__all__ = ["RelationErrors", "Relations", "evaluate_relations", "read_relations"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Relations:
    """Reference relative motions: ``times_s`` (N, 2) as (t1, t2), ``motions`` (N, 3) as the
    planar part ``(dx_m, dy_m, dyaw_rad)`` in the frame at t1."""

    times_s: FloatArray
    motions: FloatArray

    def __len__(self) -> int:
        return int(self.times_s.shape[0])


def read_relations(path: str | Path) -> Relations:
    """Read a ``.relations`` file (8 numbers a line). Blank lines and ``#`` comments are
    skipped; any other malformed line is a ValueError naming it: a reference silently read
    short would change the metric."""
    a = read_number_table(path, 8, "t1 t2 dx dy dz droll dpitch dyaw")
    return Relations(a[:, :2].copy(), a[:, [2, 3, 7]].copy())


@dataclass(frozen=True)
class RelationErrors:
    """Per-relation errors (NaN where unmatched) and their statistics over the matched ones."""

    relations: int
    matched: BoolArray  # (N,)
    translation_m: FloatArray  # (N,) |t_12 - t*_12|
    rotation_rad: FloatArray  # (N,) |wrap(yaw_12 - yaw*_12)|
    tolerance_s: float

    @property
    def num_matched(self) -> int:
        return int(np.count_nonzero(self.matched))

    def _stat(self, values: FloatArray, fn: str) -> float:
        v = values[self.matched]
        if v.size == 0:
            return math.nan
        return float(np.mean(v) if fn == "mean" else np.std(v))

    @property
    def translation_mean_m(self) -> float:
        return self._stat(self.translation_m, "mean")

    @property
    def translation_std_m(self) -> float:
        return self._stat(self.translation_m, "std")

    @property
    def rotation_mean_deg(self) -> float:
        return math.degrees(self._stat(self.rotation_rad, "mean"))

    @property
    def rotation_std_deg(self) -> float:
        return math.degrees(self._stat(self.rotation_rad, "std"))

    def summary(self) -> dict[str, Any]:
        """The figures as a JSON-ready dict (NaN where nothing matched)."""
        t2 = self.translation_m[self.matched] ** 2
        r2 = np.degrees(self.rotation_rad[self.matched]) ** 2
        return {
            "relations": self.relations,
            "matched": self.num_matched,
            "tolerance_s": self.tolerance_s,
            "translation_mean_m": self.translation_mean_m,
            "translation_std_m": self.translation_std_m,
            "translation_squared_mean_m2": float(np.mean(t2)) if t2.size else math.nan,
            "translation_squared_std_m2": float(np.std(t2)) if t2.size else math.nan,
            "rotation_mean_deg": self.rotation_mean_deg,
            "rotation_std_deg": self.rotation_std_deg,
            "rotation_squared_mean_deg2": float(np.mean(r2)) if r2.size else math.nan,
            "rotation_squared_std_deg2": float(np.std(r2)) if r2.size else math.nan,
            "translation_definition": "|t_12 - t*_12| in the frame at t1 "
            "(norm of the translation of delta*^-1 (+) delta)",
        }


def _nearest(times: FloatArray, queries: FloatArray, tolerance_s: float) -> tuple[Any, BoolArray]:
    """Index of the nearest of sorted ``times`` to each query, and whether it is in tolerance."""
    right = np.searchsorted(times, queries).clip(1, times.size - 1)
    left = right - 1
    pick = np.where(np.abs(times[left] - queries) <= np.abs(times[right] - queries), left, right)
    return pick, np.abs(times[pick] - queries) <= tolerance_s


def evaluate_relations(
    times_s: npt.ArrayLike,
    poses: npt.ArrayLike,
    relations: Relations,
    tolerance_s: float = 0.01,
) -> RelationErrors:
    """The errors of an estimated trajectory (times ``(M,)``, planar poses ``(M, 3)``)
    against ``relations``. Raises ValueError for mismatched shapes or a negative tolerance."""
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape != (t.size, 3):
        raise ValueError(f"poses must have shape ({t.size}, 3), got {p.shape}")
    if not tolerance_s >= 0.0:
        raise ValueError(f"tolerance_s must be >= 0, got {tolerance_s}")
    n = len(relations)
    if t.size == 0 or n == 0:
        nan = np.full(n, np.nan)
        return RelationErrors(n, np.zeros(n, dtype=bool), nan, nan.copy(), tolerance_s)
    order = np.argsort(t, kind="stable")
    t, p = t[order], p[order]
    if t.size == 1:
        i1 = i2 = np.zeros(n, dtype=np.int64)
        ok = (np.abs(relations.times_s[:, 0] - t[0]) <= tolerance_s) & (
            np.abs(relations.times_s[:, 1] - t[0]) <= tolerance_s
        )
    else:
        i1, ok1 = _nearest(t, relations.times_s[:, 0], tolerance_s)
        i2, ok2 = _nearest(t, relations.times_s[:, 1], tolerance_s)
        ok = ok1 & ok2
    a, b = p[i1], p[i2]
    # delta_12 = x_1^-1 (+) x_2, in the frame of x_1.
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dxw, dyw = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    est = np.column_stack([c * dxw + s * dyw, -s * dxw + c * dyw, b[:, 2] - a[:, 2]])
    ref = relations.motions
    trans = np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1])
    dyaw = est[:, 2] - ref[:, 2]
    rot = np.abs(np.arctan2(np.sin(dyaw), np.cos(dyaw)))
    return RelationErrors(
        n, ok, np.where(ok, trans, np.nan), np.where(ok, rot, np.nan), tolerance_s
    )
