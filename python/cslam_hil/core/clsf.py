"""Constrained Local Sub-map Filter fusion from the C++ core (``cslam/submap_fusion.h``).

Each vehicle runs EKF-SLAM in its own sub-map frame ``L_i`` (any filter: fusion takes a
:class:`LocalMap` as data). :class:`Clsf` holds the global state ``[o_1..o_N, m_1..m_K]``
with full covariance; :meth:`Clsf.fuse` transforms the given local maps into ``G``,
associates duplicate features, imposes them as constraints, appends new features and sets
each fused vehicle's sub-map origin to its fused global pose. The caller then restarts that
vehicle's local filter at pose 0 with zero covariance (``EkfSlam.reset_submap``).

:func:`align_constellations` finds the pose of a sub-map in ``G`` from feature positions
alone (unknown relative start), reporting "not aligned" rather than guessing.
Misuse (wrong shapes, unknown vehicle ids, invalid options) raises ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from cslam_hil import _core

__all__ = [
    "AlignmentOptions",
    "AlignmentResult",
    "Clsf",
    "FusionOptions",
    "FusionPolicy",
    "FusionSummary",
    "LocalMap",
    "align_constellations",
    "transform_local_state",
]

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike
AssociationMode = Literal["known_ids", "gated"]


def _pose(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,) as (x_m, y_m, psi_rad), got {arr.shape}")
    return arr


def _points(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {arr.shape}")
    return np.ascontiguousarray(arr)


@dataclass(frozen=True, slots=True)
class LocalMap:
    """One vehicle's sub-map: state ``[pose (3), features (2 each)]`` in its frame ``L_i``.

    ``covariance`` is the full ``(3 + 2n)`` square covariance, pose first, features in the
    order of ``feature_ids`` (a dataset label per feature; negative means unlabelled).
    """

    vehicle_id: int
    pose: FloatArray
    feature_ids: npt.NDArray[np.int64]
    features_m: FloatArray
    covariance: FloatArray

    @staticmethod
    def create(
        vehicle_id: int,
        pose: ArrayLike,
        feature_ids: ArrayLike,
        features_m: ArrayLike,
        covariance: ArrayLike,
    ) -> LocalMap:
        ids = np.asarray(feature_ids, dtype=np.int64).reshape(-1)
        pts = _points(features_m, "features_m")
        cov = np.asarray(covariance, dtype=np.float64)
        lm = LocalMap(int(vehicle_id), _pose(pose, "pose"), ids, pts, cov)
        lm.to_core()  # validates sizes, finiteness and symmetry in C++
        return lm

    @staticmethod
    def from_filter_state(
        vehicle_id: int,
        state: ArrayLike,
        covariance: ArrayLike,
        feature_ids: ArrayLike,
        vehicle_state_dim: int = 3,
        keep: npt.NDArray[np.bool_] | None = None,
    ) -> LocalMap:
        """From an EKF-SLAM state ``[pose, extra vehicle states, features]``.

        Extra vehicle states (e.g. odometry scale factors) and features not in ``keep`` are
        marginalized out, which for a Gaussian is dropping their rows and columns.
        """
        x = np.asarray(state, dtype=np.float64)
        p = np.asarray(covariance, dtype=np.float64)
        ids = np.asarray(feature_ids, dtype=np.int64).reshape(-1)
        n = ids.size
        if x.shape != (vehicle_state_dim + 2 * n,):
            raise ValueError(f"state has shape {x.shape}, expected ({vehicle_state_dim + 2 * n},)")
        keep_mask = np.ones(n, dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
        idx = [0, 1, 2]
        for k in np.flatnonzero(keep_mask):
            idx += [vehicle_state_dim + 2 * int(k), vehicle_state_dim + 2 * int(k) + 1]
        sel = np.asarray(idx, dtype=np.int64)
        feats = x[sel[3:]].reshape(-1, 2)
        return LocalMap.create(vehicle_id, x[:3], ids[keep_mask], feats, p[np.ix_(sel, sel)])

    def to_core(self) -> _core.LocalMap:
        return _core.LocalMap(
            self.vehicle_id,
            self.pose,
            [int(i) for i in self.feature_ids],
            self.features_m,
            np.ascontiguousarray(self.covariance),
        )


@dataclass(frozen=True, slots=True)
class FusionOptions:
    """Mirror of ``cslam::FusionOptions`` (see submap_fusion.h for each field's meaning)."""

    association: AssociationMode = "known_ids"
    gate_chi2: float = 13.82
    jcbb_joint_probability: float = 0.999
    jcbb_max_nodes: int = 20000
    known_id_reject_chi2: float = 0.0
    known_id_reject_min_label: int = 0
    innovation_jitter_m2: float = 0.0
    check_psd: bool = False
    psd_tolerance: float = 1e-9

    def to_core(self) -> _core.FusionOptions:
        if self.association not in ("known_ids", "gated"):
            raise ValueError(
                f"association must be 'known_ids' or 'gated', got {self.association!r}"
            )
        o = _core.FusionOptions()
        o.known_ids = self.association == "known_ids"
        o.gate_chi2 = self.gate_chi2
        o.jcbb_joint_probability = self.jcbb_joint_probability
        o.jcbb_max_nodes = self.jcbb_max_nodes
        o.known_id_reject_chi2 = self.known_id_reject_chi2
        o.known_id_reject_min_label = self.known_id_reject_min_label
        o.innovation_jitter_m2 = self.innovation_jitter_m2
        o.check_psd = self.check_psd
        o.psd_tolerance = self.psd_tolerance
        o.validate()
        return o

    def validate(self) -> None:
        self.to_core()


@dataclass(frozen=True, slots=True)
class FusionPolicy:
    """When to fuse; 0 disables a trigger. On-demand fusion is a direct :meth:`Clsf.fuse`."""

    every_ns: int = 0
    every_distance_m: float = 0.0
    every_features: int = 0

    def to_core(self) -> _core.FusionPolicy:
        p = _core.FusionPolicy()
        p.every_ns = int(self.every_ns)
        p.every_distance_m = float(self.every_distance_m)
        p.every_features = int(self.every_features)
        p.validate()
        return p

    def validate(self) -> None:
        self.to_core()

    def due(
        self, now_ns: int, last_fusion_ns: int, distance_in_submap_m: float, local_features: int
    ) -> bool:
        return bool(
            self.to_core().due(now_ns, last_fusion_ns, distance_in_submap_m, local_features)
        )


@dataclass(frozen=True, slots=True)
class FusionSummary:
    vehicles: list[int]
    duplicates_found: int
    features_added: int
    known_id_rejected: int
    jcbb_nodes: int
    global_features: int
    max_constraint_chi2: float
    joint_constraint_chi2: float
    position_trace_before_m2: list[float]
    position_trace_after_m2: list[float]
    trace_reduction: float
    psd_ok: bool
    elapsed_s: float


class Clsf:
    """The global state of CLSF: sub-map origins and global features with full covariance."""

    def __init__(self, options: FusionOptions | None = None) -> None:
        self._options = options or FusionOptions()
        self._core = _core.SubmapFusion(self._options.to_core())

    @property
    def options(self) -> FusionOptions:
        return self._options

    def add_vehicle(
        self, vehicle_id: int, origin: ArrayLike, origin_covariance: ArrayLike | None = None
    ) -> None:
        """Registers a vehicle; its first sub-map starts at ``origin`` in ``G``."""
        cov = np.zeros((3, 3)) if origin_covariance is None else np.asarray(origin_covariance)
        if cov.shape != (3, 3):
            raise ValueError(f"origin_covariance must be 3x3, got {cov.shape}")
        self._core.add_vehicle(int(vehicle_id), _pose(origin, "origin"), cov.astype(np.float64))

    def fuse(self, local_maps: Sequence[LocalMap]) -> FusionSummary:
        s = self._core.fuse([lm.to_core() for lm in local_maps])
        return FusionSummary(
            vehicles=list(s.vehicles),
            duplicates_found=s.duplicates_found,
            features_added=s.features_added,
            known_id_rejected=s.known_id_rejected,
            jcbb_nodes=s.jcbb_nodes,
            global_features=s.global_features,
            max_constraint_chi2=s.max_constraint_chi2,
            joint_constraint_chi2=s.joint_constraint_chi2,
            position_trace_before_m2=list(s.position_trace_before_m2),
            position_trace_after_m2=list(s.position_trace_after_m2),
            trace_reduction=s.trace_reduction,
            psd_ok=s.psd_ok,
            elapsed_s=s.elapsed_s,
        )

    def marginalize_features(self, labels: Sequence[int]) -> int:
        """Drops the global features with these labels (exact marginalization)."""
        return int(self._core.marginalize_features([int(i) for i in labels]))

    def vehicle_global_pose(self, local_map: LocalMap) -> tuple[FloatArray, FloatArray]:
        """``(o_i (+) x_v, its 3x3 covariance)``: vehicle i's pose in ``G`` right now."""
        pose, cov = self._core.vehicle_global_pose(local_map.to_core())
        return np.asarray(pose), np.asarray(cov)

    def origin(self, vehicle_id: int) -> tuple[FloatArray, FloatArray]:
        """Current sub-map origin of a vehicle in ``G`` and its covariance."""
        i = self._core.origin_index(int(vehicle_id))
        x = np.asarray(self._core.state)
        p = np.asarray(self._core.covariance)
        return x[i : i + 3].copy(), p[i : i + 3, i : i + 3].copy()

    @property
    def state(self) -> FloatArray:
        return np.asarray(self._core.state)

    @property
    def covariance(self) -> FloatArray:
        return np.asarray(self._core.covariance)

    @property
    def feature_ids(self) -> npt.NDArray[np.int64]:
        return np.asarray(self._core.feature_ids, dtype=np.int64)

    @property
    def vehicle_ids(self) -> list[int]:
        return list(self._core.vehicle_ids)

    @property
    def num_features(self) -> int:
        return int(self._core.num_features)

    def feature_positions(self) -> FloatArray:
        return np.asarray(self._core.feature_positions())

    def feature_index(self, k: int) -> int:
        """Offset of global feature ``k`` in :attr:`state`."""
        return int(self._core.feature_index(int(k)))

    def origin_index(self, vehicle_id: int) -> int:
        """Offset of a vehicle's sub-map origin in :attr:`state`."""
        return int(self._core.origin_index(int(vehicle_id)))


def transform_local_state(
    origin: ArrayLike, local_state: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(o (+) local, J_out_origin, J_out_local)`` for a state ``[pose, features...]``."""
    out, J_o, J_l = _core.clsf_transform_local_state(
        _pose(origin, "origin"), np.asarray(local_state, dtype=np.float64)
    )
    return np.asarray(out), np.asarray(J_o), np.asarray(J_l)


@dataclass(frozen=True, slots=True)
class AlignmentOptions:
    """Mirror of ``cslam::AlignmentOptions`` (see feature_alignment.h)."""

    inlier_distance_m: float = 1.0
    pair_distance_tolerance_m: float = 1.0
    min_pair_length_m: float = 2.0
    min_inliers: int = 4
    ambiguity_margin: int = 1
    max_hypotheses: int = 50000
    seed: int = 1
    point_sigma_m: float = 0.3

    def to_core(self) -> _core.AlignmentOptions:
        o = _core.AlignmentOptions()
        o.inlier_distance_m = self.inlier_distance_m
        o.pair_distance_tolerance_m = self.pair_distance_tolerance_m
        o.min_pair_length_m = self.min_pair_length_m
        o.min_inliers = self.min_inliers
        o.ambiguity_margin = self.ambiguity_margin
        o.max_hypotheses = self.max_hypotheses
        o.seed = self.seed
        o.point_sigma_m = self.point_sigma_m
        o.validate()
        return o


@dataclass(frozen=True, slots=True)
class AlignmentResult:
    aligned: bool
    reason: str
    T_global_local: FloatArray
    covariance: FloatArray
    inliers: int
    runner_up_inliers: int
    hypotheses: int
    rms_residual_m: float
    correspondences: list[tuple[int, int]] = field(default_factory=list)


def align_constellations(
    local_m: ArrayLike, global_m: ArrayLike, options: AlignmentOptions | None = None
) -> AlignmentResult:
    """Pose of a sub-map frame in ``G`` from feature positions alone (rows are features)."""
    r = _core.align_constellations(
        _points(local_m, "local_m"),
        _points(global_m, "global_m"),
        (options or AlignmentOptions()).to_core(),
    )
    return AlignmentResult(
        aligned=r.aligned,
        reason=r.reason,
        T_global_local=np.asarray(r.T_global_local),
        covariance=np.asarray(r.covariance),
        inliers=r.inliers,
        runner_up_inliers=r.runner_up_inliers,
        hypotheses=r.hypotheses,
        rms_residual_m=r.rms_residual_m,
        correspondences=[(int(a), int(b)) for a, b in r.correspondences],
    )
