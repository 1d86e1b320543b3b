"""Place recognition on 2D laser scans and geometric verification of loop candidates, from
the C++ core (``cpp/include/cslam/place_recognition.h``, ``loop_verification.h``).

A scan is a float64 ``(2, N)`` array of points in the sensor frame, columns in beam order
(``xy.T`` of an ``(N, 2)`` C-ordered array is passed without a copy). Keypoints are corners of
the scanned outline, each with a rotation-invariant shape context; a keyframe's global
descriptor is its HALOC hash (the unit descriptors projected on fixed seeded orthogonal
vectors, averaged per range bucket, compared by L1) or its 2D Scan Context; the databases
return the k nearest keyframes, never the most recent ones. :func:`verify_loop` then decides
by RANSAC with a 2-point SE(2) model. ``docs/place-recognition.md`` explains the choices.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from cslam_hil import _core

__all__ = [
    "HalocDatabase",
    "HalocHasher",
    "HalocOptions",
    "LoopVerification",
    "LoopVerificationOptions",
    "PlaceCandidate",
    "RetrievalOptions",
    "ScanContext",
    "ScanContextDatabase",
    "ScanContextOptions",
    "ScanKeypointOptions",
    "ScanKeypoints",
    "extract_scan_keypoints",
    "haloc_distance",
    "make_scan_context",
    "match_descriptors",
    "ransac_se2",
    "scan_context_distance",
    "verify_loop",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int32]

ScanKeypoints = _core.ScanKeypoints
ScanContext = _core.ScanContext
PlaceCandidate = _core.PlaceCandidate
HalocHasher = _core.HalocHasher


_CoreOptions = TypeVar("_CoreOptions")


def _to_core(options: Any, core_type: type[_CoreOptions]) -> _CoreOptions:
    out = core_type()
    for f in dataclasses.fields(options):
        setattr(out, f.name, getattr(options, f.name))
    return out


@dataclass(frozen=True, slots=True)
class ScanKeypointOptions:
    """Mirror of ``cslam::ScanKeypointOptions``; see the header for each field's meaning."""

    curvature_radius_m: float = 0.5
    """Returns within this (along the scan) are a point's neighbourhood, m."""
    min_neighbors_per_side: int = 3
    """A neighbourhood needs this many returns on each side."""
    max_gap_m: float = 0.4
    """Consecutive returns farther apart are on different surfaces, m."""
    min_curvature: float = 0.06
    """Smallest normalized eigenvalue of a keypoint's neighbourhood (0.2 for a right angle)."""
    nms_radius_m: float = 0.6
    """A keypoint is the highest curvature within this, m."""
    max_keypoints: int = 64
    """At most this many keypoints (0 = no limit)."""
    support_radius_m: float = 4.0
    """The shape context counts points within this of the keypoint, m."""
    inner_radius_m: float = 0.25
    """End of the innermost ring (rings are log-spaced out to the support), m."""
    num_rings: int = 5
    num_sectors: int = 12
    max_point_weight_m: float = 0.2
    """A return stands for at most this much surface length, m."""

    def to_core(self) -> _core.ScanKeypointOptions:
        return _to_core(self, _core.ScanKeypointOptions)

    def validate(self) -> None:
        """Raise ValueError naming the first field out of range (the C++ check)."""
        self.to_core().validate()

    @property
    def descriptor_size(self) -> int:
        return self.num_rings * self.num_sectors


@dataclass(frozen=True, slots=True)
class HalocOptions:
    """Mirror of ``cslam::HalocOptions``."""

    num_projections: int = 16
    """Number of orthogonal projection vectors (at most the descriptor size)."""
    bucket_edges_m: tuple[float, ...] = (2.0, 4.0, 8.0)
    """Upper edges of the keypoint range buckets, m (the last bucket is open)."""
    seed: int = 20160401
    """Seed of the projection vectors: the same on every vehicle that compares hashes."""

    def to_core(self) -> _core.HalocOptions:
        out = _core.HalocOptions()
        out.num_projections = self.num_projections
        out.bucket_edges_m = list(self.bucket_edges_m)
        out.seed = self.seed
        return out

    def validate(self) -> None:
        self.to_core().validate()

    @property
    def hash_size(self) -> int:
        return self.num_projections * (len(self.bucket_edges_m) + 1)

    def hasher(self, descriptor_size: int) -> _core.HalocHasher:
        """The hasher for descriptors of this width (holds the projection vectors)."""
        return _core.HalocHasher(descriptor_size, self.to_core())


@dataclass(frozen=True, slots=True)
class ScanContextOptions:
    """Mirror of ``cslam::ScanContextOptions``."""

    num_rings: int = 20
    num_sectors: int = 60
    max_range_m: float = 20.0
    """Returns beyond this are left out, m."""
    min_common_sectors: int = 6
    """Fewer occupied columns in common (at the best shift) means distance 1."""

    def to_core(self) -> _core.ScanContextOptions:
        return _to_core(self, _core.ScanContextOptions)

    def validate(self) -> None:
        self.to_core().validate()


@dataclass(frozen=True, slots=True)
class RetrievalOptions:
    """Mirror of ``cslam::RetrievalOptions``."""

    k: int = 5
    """Candidates returned by a query."""
    exclude_recent_keyframes: int = 30
    """The most recent keyframes of the database are never returned."""
    exclude_window_ns: int = 0
    """Neither are keyframes stamped within this of the query, ns (0 = off)."""
    ring_key_candidates: int = 20
    """Scan Context: ring-key neighbours that get the full shift search."""

    def to_core(self) -> _core.RetrievalOptions:
        return _to_core(self, _core.RetrievalOptions)

    def validate(self) -> None:
        self.to_core().validate()


@dataclass(frozen=True, slots=True)
class LoopVerificationOptions:
    """Mirror of ``cslam::LoopVerificationOptions``."""

    max_descriptor_distance: float = 1.0
    """Correspondences: descriptor L2 distance at most this (unit descriptors: 0..2)."""
    matches_per_keypoint: int = 2
    """Each keypoint of a keeps this many nearest keypoints of b."""
    inlier_threshold_m: float = 0.2
    """Inlier when |a - T b| is at most this, m."""
    min_sample_separation_m: float = 0.5
    """The two correspondences of a sample are at least this far apart in a, m."""
    max_iterations: int = 1000
    """RANSAC samples (every pair when there are fewer)."""
    min_inliers: int = 8
    """Fewer inliers after refinement: rejected (docs/place-recognition.md says why 8)."""
    second_hypothesis_ratio: float = 0.8
    """Ambiguous when a distinct hypothesis has this fraction of the best's inliers."""
    distinct_displacement_m: float = 0.5
    """A hypothesis moving one of the best's inliers by more than this is distinct, m."""
    keypoint_sigma_m: float = 0.05
    """Floor of the keypoint noise in the closure's covariance, m."""
    seed: int = 1

    def to_core(self) -> _core.LoopVerificationOptions:
        return _to_core(self, _core.LoopVerificationOptions)

    def validate(self) -> None:
        self.to_core().validate()


@dataclass(frozen=True, slots=True)
class LoopVerification:
    """The verdict on one candidate: ``transform`` is T_a_b (x, y, theta), the pose of scan
    b's sensor frame in scan a's; ``reason`` is accepted, too_few_correspondences,
    too_few_inliers or ambiguous."""

    accepted: bool
    reason: str
    transform: FloatArray
    inliers: int
    second_inliers: int
    correspondences: int
    rms_residual_m: float
    covariance: FloatArray
    inlier_pairs: IntArray = field(repr=False)

    @staticmethod
    def from_core(r: _core.LoopVerificationResult) -> LoopVerification:
        return LoopVerification(
            accepted=bool(r.accepted),
            reason=str(r.reason),
            transform=np.array(r.transform, dtype=np.float64),
            inliers=int(r.inliers),
            second_inliers=int(r.second_inliers),
            correspondences=int(r.correspondences),
            rms_residual_m=float(r.rms_residual_m),
            covariance=np.array(r.covariance, dtype=np.float64),
            inlier_pairs=np.asarray(r.inlier_pairs, dtype=np.int32),
        )


def _points(points_m: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(points_m, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != 2:
        raise ValueError(f"scan points must be a (2, N) array, got shape {arr.shape}")
    return arr


def extract_scan_keypoints(
    points_m: npt.ArrayLike, options: ScanKeypointOptions | None = None
) -> _core.ScanKeypoints:
    """Corner keypoints of one scan, ordered by decreasing curvature, with shape contexts."""
    opts = (options or ScanKeypointOptions()).to_core()
    return _core.extract_scan_keypoints(_points(points_m), opts)


def haloc_distance(a: npt.ArrayLike, b: npt.ArrayLike) -> float:
    """L1 distance of two HALOC hashes."""
    return float(
        _core.haloc_distance(np.asarray(a, dtype=np.float32), np.asarray(b, dtype=np.float32))
    )


def make_scan_context(
    points_m: npt.ArrayLike, options: ScanContextOptions | None = None
) -> _core.ScanContext:
    """The 2D Scan Context (occupancy of a polar grid) and its ring key."""
    return _core.make_scan_context(_points(points_m), (options or ScanContextOptions()).to_core())


def scan_context_distance(
    a: _core.ScanContext, b: _core.ScanContext, min_common_sectors: int = 6
) -> tuple[float, int]:
    """(distance 0..1, column shift of b that best matches a)."""
    distance, shift = _core.scan_context_distance(a, b, min_common_sectors)
    return float(distance), int(shift)


class HalocDatabase:
    """Keyframe hashes with top-k L1 retrieval that skips the most recent keyframes."""

    def __init__(self, hash_size: int, options: RetrievalOptions | None = None) -> None:
        self._db = _core.HalocDatabase(hash_size, (options or RetrievalOptions()).to_core())

    def add(self, keyframe_id: int, stamp_ns: int, hash_: npt.ArrayLike) -> None:
        self._db.add(keyframe_id, stamp_ns, np.asarray(hash_, dtype=np.float32))

    def query(
        self, hash_: npt.ArrayLike, stamp_ns: int, k: int = -1, brute_force: bool = False
    ) -> list[_core.PlaceCandidate]:
        """The k nearest admissible keyframes, nearest first (``brute_force``: the reference
        scalar loop, same answer, for measurements)."""
        h = np.asarray(hash_, dtype=np.float32)
        if brute_force:
            return list(self._db.query_brute_force(h, stamp_ns, k))
        return list(self._db.query(h, stamp_ns, k))

    def __len__(self) -> int:
        return len(self._db)


class ScanContextDatabase:
    """Scan Contexts ranked by ring key, then by the column-shift distance."""

    def __init__(
        self,
        context_options: ScanContextOptions | None = None,
        options: RetrievalOptions | None = None,
    ) -> None:
        self._db = _core.ScanContextDatabase(
            (context_options or ScanContextOptions()).to_core(),
            (options or RetrievalOptions()).to_core(),
        )

    def add(self, keyframe_id: int, stamp_ns: int, context: _core.ScanContext) -> None:
        self._db.add(keyframe_id, stamp_ns, context)

    def query(
        self, context: _core.ScanContext, stamp_ns: int, k: int = -1, brute_force: bool = False
    ) -> list[_core.PlaceCandidate]:
        if brute_force:
            return list(self._db.query_brute_force(context, stamp_ns, k))
        return list(self._db.query(context, stamp_ns, k))

    def __len__(self) -> int:
        return len(self._db)


def match_descriptors(
    a: _core.ScanKeypoints,
    b: _core.ScanKeypoints,
    options: LoopVerificationOptions | None = None,
) -> tuple[IntArray, FloatArray]:
    """Descriptor correspondences: (pairs (M, 2) of keypoint indices, distances (M,))."""
    opts = (options or LoopVerificationOptions()).to_core()
    pairs, distances = _core.match_descriptors(a.descriptors, b.descriptors, opts)
    return np.asarray(pairs, dtype=np.int32), np.asarray(distances, dtype=np.float64)


def ransac_se2(
    points_a: npt.ArrayLike,
    points_b: npt.ArrayLike,
    pairs: npt.ArrayLike,
    options: LoopVerificationOptions | None = None,
) -> LoopVerification:
    """RANSAC, refinement, covariance and the ambiguity test on given correspondences."""
    p = np.ascontiguousarray(pairs, dtype=np.int32).reshape(-1, 2)
    opts = (options or LoopVerificationOptions()).to_core()
    return LoopVerification.from_core(
        _core.ransac_se2(_points(points_a), _points(points_b), p, opts)
    )


def verify_loop(
    a: _core.ScanKeypoints,
    b: _core.ScanKeypoints,
    options: LoopVerificationOptions | None = None,
) -> LoopVerification:
    """Match descriptors, then :func:`ransac_se2`: the verdict on candidate pair (a, b)."""
    opts = (options or LoopVerificationOptions()).to_core()
    return LoopVerification.from_core(_core.verify_loop(a, b, opts))
