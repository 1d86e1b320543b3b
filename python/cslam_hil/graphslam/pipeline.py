"""Single-session laser graph SLAM: keyframes, scan-to-map odometry, loop closures, back end.

Per record of a :class:`~cslam_hil.graphslam.sources.LaserLog` (docs/graph-slam.md):

1. The keyframe selector (C++) looks at the wheel odometry; scans between keyframes are
   only carried by odometry (the outputs interpolate them).
2. A keyframe's scan is matched by point-to-line ICP (C++, Ceres) against the local map (the
   last ``local_map_keyframes`` keyframes placed at their current graph poses), seeded and
   regularized by the odometry increment; the match and its information become the
   odometry edge. A failed match falls back to the odometry with its noise model.
3. Loop closures: every candidate source (proximity in the current estimate; place
   recognition when available) proposes earlier keyframes; each is verified by an exact
   correlative search over a window (rejecting ambiguous places), refined by ICP and
   accepted only with a strict fitness, inlier and residual test.
4. The incremental back end (C++ IncrementalPoseGraph) updates a window after every
   keyframe, runs a time-bounded global solve after each accepted closure, and loop edges
   carry dynamic covariance scaling; at the end a global solve with the outlier mechanism
   (DCS, then switch off the still-inconsistent closures and re-solve) gives the result.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
import numpy.typing as npt

from cslam_hil.core.loop_consistency import ConsistencyOptions, LoopConsistencyFilter
from cslam_hil.core.pose_graph import (
    EdgeKind,
    IncrementalOptions,
    IncrementalPoseGraph,
    OutlierOptions,
    PoseGraphOptions,
    RobustKernel,
)
from cslam_hil.core.scan_matching import (
    CorrelativeOptions,
    IcpOptions,
    KeyframeOptions,
    KeyframeSelector,
    NormalOptions,
    PointMap,
    ScanMatch,
    correlative_search,
    match_scan,
    scan_normals,
)
from cslam_hil.core.se2 import between as _between
from cslam_hil.core.se2 import compose as _compose
from cslam_hil.core.se2 import transform_point
from cslam_hil.graphslam.result import Closure, GraphEdge, GraphSlamResult
from cslam_hil.graphslam.sources import LaserLog, LaserRecord

__all__ = [
    "BackEndOptions",
    "CandidateSource",
    "GraphSlamOptions",
    "LoopOptions",
    "OdometryNoise",
    "PlaceMatch",
    "ProximityCandidates",
    "SessionBackEnd",
    "SessionSlam",
    "SessionState",
    "run_graph_slam",
    "verify_place",
]

FloatArray = npt.NDArray[np.float64]


def _rotate(theta: float, v: FloatArray) -> FloatArray:
    """Directions (normals) turned by ``theta``: a transform without translation."""
    return transform_point((0.0, 0.0, theta), v)


# ---------------------------------------------------------------------------- options


@dataclass(frozen=True)
class OdometryNoise:
    """Wheel-odometry noise of one keyframe increment: sigma = floor + rate * motion.

    It weighs the odometry prior of the scan-to-map match (it decides only where the scene
    does not, e.g. along a corridor) and is the edge when a match fails.
    """

    sigma_xy_m: float = 0.02  # floor of the translation sigma
    sigma_xy_per_m: float = 0.1  # translation sigma per metre travelled
    sigma_theta_rad: float = 0.01  # floor of the heading sigma
    sigma_theta_per_rad: float = 0.1  # heading sigma per radian turned
    sigma_theta_per_m: float = 0.05  # heading sigma per metre travelled (slip)

    def validate(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise ValueError(f"OdometryNoise.{name} must be finite and >= 0, got {v}")
        if self.sigma_xy_m <= 0.0 or self.sigma_theta_rad <= 0.0:
            raise ValueError("OdometryNoise.sigma_xy_m and sigma_theta_rad must be > 0")

    def information(self, delta: FloatArray) -> FloatArray:
        d = math.hypot(delta[0], delta[1])
        sxy = self.sigma_xy_m + self.sigma_xy_per_m * d
        sth = (
            self.sigma_theta_rad
            + self.sigma_theta_per_rad * abs(delta[2])
            + self.sigma_theta_per_m * d
        )
        return np.diag([1.0 / sxy**2, 1.0 / sxy**2, 1.0 / sth**2])


@dataclass(frozen=True)
class LoopOptions:
    """Loop-closure candidates and their verification."""

    # Proximity candidates lie within search_radius_m + gate_per_m * (path length since the
    # candidate) of the current estimate, at most max_search_radius_m: the estimate drifts.
    search_radius_m: float = 3.0
    max_search_radius_m: float = 12.0
    max_window_m: float = 8.0  # the correlative window is the gate, at most this
    max_ambiguity_chi2: float = 9.21  # look-alike within this Mahalanobis^2 of the match: fine
    min_travel_m: float = 8.0  # ... and at least this far back along the path
    max_candidates: int = 2  # verified per keyframe and source, nearest first
    reference_keyframes: int = 4  # the candidate's neighbours on each side join its map
    # The newest keyframe's predecessors join its scan: a 180-degree scan alone often sees
    # too little of a place to be told from a look-alike; a few metres of travel see more.
    query_keyframes: int = 4
    min_score: float = 0.35  # correlative score (mean likelihood) required
    min_fitness: float = 0.55  # fraction of the scan's points within inlier_m after ICP
    min_inliers: int = 60  # inlier points after ICP
    max_rms_m: float = 0.05  # RMS point-to-line residual of the inliers after ICP
    max_refine_shift_m: float = 0.3  # ICP may move the correlative pose by at most this
    # A closure may correct the estimate by at most gate_m + gate_per_m * (path length since
    # the candidate): drift grows with travel, a look-alike place need not respect it.
    gate_m: float = 0.5
    gate_per_m: float = 0.05
    # ... or by this many standard deviations of the odometry chain's drift between the two
    # keyframes (its largest axis; the consistency test's scaled covariance), if larger:
    # along a corridor the scan matches leave the axis to the odometry, which drifts faster
    # there than the path-length rule says. 0: the path-length rule alone.
    gate_sigma: float = 3.0
    # A rejected candidate (and its neighbours within reference_keyframes, which see the same
    # place) is verified again only this many keyframes later: consecutive keyframes see
    # nearly the same scan from nearly the same pose, so a rejection mostly repeats, and the
    # correlative search of rejected candidates was most of the pipeline's time. 1: every
    # keyframe.
    retry_keyframes: int = 3
    correlative: CorrelativeOptions = field(default_factory=CorrelativeOptions)
    icp: IcpOptions = field(default_factory=IcpOptions)

    def validate(self) -> None:
        if not 0.0 < self.search_radius_m <= self.max_search_radius_m:
            raise ValueError("LoopOptions: need 0 < search_radius_m <= max_search_radius_m")
        if not (self.max_window_m > 0.0 and self.gate_m > 0.0 and self.gate_per_m >= 0.0):
            raise ValueError("LoopOptions: max_window_m, gate_m > 0 and gate_per_m >= 0 required")
        if not (self.gate_sigma >= 0.0 and math.isfinite(self.gate_sigma)):
            raise ValueError("LoopOptions.gate_sigma must be finite and >= 0")
        if not self.min_travel_m >= 0.0:
            raise ValueError("LoopOptions.min_travel_m must be >= 0")
        if self.max_candidates < 0 or self.reference_keyframes < 0 or self.query_keyframes < 0:
            raise ValueError(
                "LoopOptions.max_candidates, reference_keyframes and query_keyframes must be >= 0"
            )
        if not (0.0 <= self.min_score <= 1.0 and 0.0 <= self.min_fitness <= 1.0):
            raise ValueError("LoopOptions.min_score and min_fitness must be in [0, 1]")
        if self.min_inliers < 3 or not self.max_rms_m > 0.0 or not self.max_refine_shift_m > 0:
            raise ValueError("LoopOptions: min_inliers >= 3, max_rms_m and shift > 0 required")
        if self.retry_keyframes < 1:
            raise ValueError("LoopOptions.retry_keyframes must be >= 1")
        self.correlative.validate()
        self.icp.validate()


@dataclass(frozen=True)
class BackEndOptions:
    """The incremental back end and the outlier handling of loop closures."""

    incremental: IncrementalOptions = field(
        default_factory=lambda: IncrementalOptions(global_every=0)
    )
    # Online, loop edges carry a Huber kernel (whitened width): a verified closure after a
    # long loop must be able to pull the drift in, which a redescending kernel would refuse;
    # the final solve's outlier mechanism then removes what stays inconsistent.
    loop_huber_width: float = 3.0
    # The global solve after an accepted closure is bounded by iterations, not wall time, so
    # that a result does not depend on the machine's load.
    closure_solve_iterations: int = 10
    final_outliers: OutlierOptions = field(
        default_factory=lambda: OutlierOptions(enabled=True, dcs_phi=5.0, reject_chi2=0.0)
    )
    # Pairwise consistency of loop closures before they act on the graph (None: every
    # closure enters): a closure is active only while it belongs to the largest set of
    # closures that agree with each other through the odometry between them.
    consistency: ConsistencyOptions | None = field(default_factory=ConsistencyOptions)
    # The odometry edges' covariance in that test is theirs times this: the scan-to-map
    # match's information describes the match's local fit, not the drift of a chain of
    # matches (twice the smallest factor that keeps every ACES closure; docs/graph-slam.md).
    consistency_odometry_scale: float = 8.0

    def validate(self) -> None:
        self.incremental.to_core()
        PoseGraphOptions(outliers=self.final_outliers).to_core()
        if self.consistency is not None:
            self.consistency.validate()
        if not (
            self.consistency_odometry_scale > 0.0 and math.isfinite(self.consistency_odometry_scale)
        ):
            raise ValueError("BackEndOptions.consistency_odometry_scale must be finite and > 0")
        if not self.loop_huber_width > 0.0:
            raise ValueError("BackEndOptions.loop_huber_width must be > 0")
        if self.closure_solve_iterations < 1:
            raise ValueError("BackEndOptions.closure_solve_iterations must be >= 1")


@dataclass(frozen=True)
class GraphSlamOptions:
    """Every parameter of the pipeline; C++ parts mirror their Options structs."""

    keyframes: KeyframeOptions = field(default_factory=KeyframeOptions)
    normals: NormalOptions = field(default_factory=NormalOptions)
    icp: IcpOptions = field(default_factory=IcpOptions)
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    loops: LoopOptions = field(default_factory=LoopOptions)
    backend: BackEndOptions = field(default_factory=BackEndOptions)
    local_map_keyframes: int = 10  # keyframes in the scan-to-map odometry's local map
    min_range_m: float = 0.1  # returns closer than this are dropped (the robot itself)
    max_range_m: float = 30.0  # ... and farther (sparse, and hit by angular error)
    min_tracking_fitness: float = 0.3  # a keyframe match below this falls back to odometry
    map_cell_m: float = 0.5  # hash cell of the point maps (>= the association radius)

    def validate(self) -> None:
        self.keyframes.validate()
        self.normals.validate()
        self.icp.validate()
        self.odometry.validate()
        self.loops.validate()
        self.backend.validate()
        if self.local_map_keyframes < 1:
            raise ValueError("local_map_keyframes must be >= 1")
        if not (0.0 <= self.min_range_m < self.max_range_m):
            raise ValueError("need 0 <= min_range_m < max_range_m")
        if not 0.0 <= self.min_tracking_fitness <= 1.0:
            raise ValueError("min_tracking_fitness must be in [0, 1]")
        if not self.map_cell_m > 0.0:
            raise ValueError("map_cell_m must be > 0")


# ---------------------------------------------------------------------------- state


@dataclass
class SessionState:
    """What candidate sources may look at: the keyframes so far and their estimates."""

    points: list[FloatArray] = field(default_factory=list)  # robot frame, beam order
    normals: list[FloatArray] = field(default_factory=list)
    valid: list[npt.NDArray[np.bool_]] = field(default_factory=list)
    times_s: list[float] = field(default_factory=list)
    record_index: list[int] = field(default_factory=list)
    odometry: list[FloatArray] = field(default_factory=list)
    travel_m: list[float] = field(default_factory=list)  # path length up to each keyframe
    poses: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # current estimates
    # Keyframes whose region was verified and rejected too recently to be worth verifying
    # again now (LoopOptions.retry_keyframes): a source should propose others instead.
    resting: frozenset[int] = frozenset()

    @property
    def num_keyframes(self) -> int:
        return len(self.points)


class CandidateSource(Protocol):
    """Proposes earlier keyframes that may close a loop with ``keyframe`` (the newest)."""

    @property
    def name(self) -> str: ...

    def candidates(self, keyframe: int, state: SessionState) -> list[int]: ...


@dataclass(frozen=True)
class ProximityCandidates:
    """Earlier keyframes near the current estimate, far enough back along the path."""

    options: LoopOptions
    name: str = "proximity"

    def candidates(self, keyframe: int, state: SessionState) -> list[int]:
        travel = np.asarray(state.travel_m)
        old = np.flatnonzero(travel[keyframe] - travel[:keyframe] >= self.options.min_travel_m)
        if old.size == 0:
            return []
        o = self.options
        d = np.hypot(*(state.poses[old, :2] - state.poses[keyframe, :2]).T)
        radius = np.minimum(
            o.search_radius_m + o.gate_per_m * (travel[keyframe] - travel[old]),
            o.max_search_radius_m,
        )
        # Resting keyframes are left out before ranking, not after: the nearest keyframes in
        # a drifted estimate may be the wrong ones, and once they have been tried the next
        # nearest get their turn, so the search walks outward along the earlier path.
        inside = (d <= radius) & ~np.isin(old, np.fromiter(state.resting, dtype=np.int64))
        near = old[inside]
        order = np.argsort(d[inside])
        picked: list[int] = []
        for i in near[order]:
            # Spread the verifications: the neighbours of a picked keyframe see the same place.
            if all(abs(int(i) - j) > 2 * self.options.reference_keyframes for j in picked):
                picked.append(int(i))
            if len(picked) >= self.options.max_candidates:
                break
        return picked


# ---------------------------------------------------------------------------- pipeline


@dataclass(frozen=True)
class PlaceMatch:
    """The verdict of :func:`verify_place`: ``transform`` is the scan's pose in the map's
    frame as matched (zeros when nothing matched), ``information`` that of the ICP match."""

    ok: bool
    reason: str
    transform: FloatArray
    inliers: int = 0
    fitness: float = 0.0
    information: FloatArray = field(default_factory=lambda: np.zeros((3, 3)))


def verify_place(
    ref_pts: FloatArray,
    ref_nrm: FloatArray,
    scan: FloatArray,
    guess: FloatArray,
    window: CorrelativeOptions,
    loops: LoopOptions,
    map_cell_m: float,
    gate_m: float = math.inf,
) -> PlaceMatch:
    """Is ``scan`` (points in its own frame) seen from near ``guess`` in the map ``ref_pts``
    (with normals)? An exact correlative search over ``window`` around the guess, refined by
    ICP, then every test of :class:`LoopOptions`: the score, no distinct look-alike pose, a
    correction of the guess within ``gate_m``, ICP staying at the correlative optimum, the
    fitness, the inlier count and the residual. Used within a session and between sessions.
    """
    lo = loops
    zero = np.zeros(3)
    if len(scan) < lo.min_inliers:
        return PlaceMatch(False, "too few points in the scan", zero)
    if len(ref_pts) < lo.min_inliers:
        return PlaceMatch(False, "too few points in the candidate's map", zero)
    c = correlative_search(ref_pts, scan, guess, window)
    if c.score < lo.min_score:
        return PlaceMatch(False, f"correlative score {c.score:.2f} < {lo.min_score}", c.pose)
    m = match_scan(PointMap(ref_pts, ref_nrm, map_cell_m), scan, c.pose, lo.icp)
    if not m.ok:
        return PlaceMatch(False, f"ICP: {m.reason}", c.pose)
    if c.second_score > 0.0:
        # A look-alike pose is tolerated only where the match's own information already
        # says it cannot tell the two apart (along a corridor); anywhere else it is a
        # second place that fits, and the closure is ambiguous.
        off = _between(m.pose, c.second_pose)
        d2 = float(off @ m.information @ off)
        if d2 > lo.max_ambiguity_chi2:
            return PlaceMatch(
                False,
                f"ambiguous: a distinct pose scores {c.second_score:.2f} vs {c.score:.2f}",
                c.pose,
            )
    failure = ""
    correction = math.hypot(*_between(guess, m.pose)[:2])
    if correction > gate_m:
        failure = f"corrects the estimate by {correction:.2f} m > gate {gate_m:.2f} m"
    elif math.hypot(*(m.pose[:2] - c.pose[:2])) > lo.max_refine_shift_m:
        failure = "ICP left the correlative optimum"
    elif m.fitness < lo.min_fitness:
        failure = f"fitness {m.fitness:.2f} < {lo.min_fitness}"
    elif m.inliers < lo.min_inliers:
        failure = f"{m.inliers} inliers < {lo.min_inliers}"
    elif m.rms_m > lo.max_rms_m:
        failure = f"rms {m.rms_m:.3f} m > {lo.max_rms_m}"
    if failure:
        return PlaceMatch(False, failure, m.pose, m.inliers, m.fitness)
    return PlaceMatch(True, "accepted", m.pose, m.inliers, m.fitness, m.information)


def _robot_points(rec: LaserRecord, opts: GraphSlamOptions) -> FloatArray:
    r = rec.ranges_m
    a = rec.angles_rad
    ok = np.isfinite(r) & (r >= opts.min_range_m) & (r <= opts.max_range_m)
    pts = np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])])
    return transform_point(np.asarray(rec.laser_offset, dtype=np.float64), pts)


class SessionBackEnd:
    """The incremental back end of one session (also replays a graph in the tests).

    Keyframes arrive in order with their odometry edge. A loop closure first meets the
    pairwise consistency filter: its edge is active only while the closure belongs to the
    largest mutually consistent set, and a later closure may switch earlier ones on or off.
    Active loop edges carry a Huber kernel online. :meth:`update` bounds the work per
    keyframe: a window solve, plus an iteration-bounded global solve when a loop was closed
    or the consistent set changed. :meth:`finish` solves globally with the outlier mechanism
    and returns every loop edge that ends switched off.
    """

    def __init__(self, options: BackEndOptions) -> None:
        options.validate()
        self.o = options
        self.graph = IncrementalPoseGraph(2, options.incremental)
        self.loop_edges: list[int] = []
        self.num_nodes = 0
        self.filter = (
            LoopConsistencyFilter(options.consistency) if options.consistency is not None else None
        )
        self._filter_edges: list[int] = []  # filter closure index -> graph edge
        self._set_changed = False

    def add_keyframe(self, pose: FloatArray, z: FloatArray | None, info: FloatArray | None) -> None:
        k = self.num_nodes
        if self.filter is not None:
            if k == 0:
                self.filter.add_chain(pose)
            elif z is None or info is None:
                raise ValueError(f"keyframe {k} needs its odometry edge for the consistency test")
            else:
                self.filter.add_odometry(0, z, np.asarray(info) / self.o.consistency_odometry_scale)
        self.graph.add_node(k, pose)
        if k > 0 and z is not None and info is not None:
            self.graph.add_edge(k - 1, k, z, info, kind=EdgeKind.ODOMETRY)
        self.num_nodes += 1

    def add_loop(self, i: int, k: int, z: FloatArray, info: FloatArray) -> int:
        """Adds the closure's edge (active or not, as the consistency filter decides)."""
        e = self.graph.add_edge(
            i,
            k,
            z,
            info,
            kernel=RobustKernel.HUBER,
            width=self.o.loop_huber_width,
            kind=EdgeKind.LOOP_CLOSURE,
        )
        self.loop_edges.append(e)
        if self.filter is not None:
            self._filter_edges.append(e)
            changed = self.filter.add_closure(0, i, 0, k, z, info)
            g = self.graph.graph
            g.set_edge_active(e, self.filter.accepted(len(self._filter_edges) - 1))
            for c in changed:
                g.set_edge_active(self._filter_edges[c], self.filter.accepted(c))
            self._set_changed = self._set_changed or bool(changed)
        return e

    def drift_covariance(self, i: int, k: int) -> FloatArray | None:
        """The odometry chain's drift between keyframes i and k in k's frame, as the
        consistency test weighs it (scaled); None without the consistency filter."""
        if self.filter is None:
            return None
        w = self.filter.drift_covariance(0, i, k, frame=k)
        return w * self.o.consistency_odometry_scale

    def pairwise_rejected(self) -> set[int]:
        """Loop edges the consistency filter holds out of the graph now."""
        if self.filter is None:
            return set()
        return {e for c, e in enumerate(self._filter_edges) if not self.filter.accepted(c)}

    def update(self, closed_loop: bool) -> FloatArray:
        """Re-optimizes after the newest keyframe; returns every keyframe's pose."""
        self.graph.update()
        if closed_loop or self._set_changed:
            self.graph.graph.optimize(
                replace(
                    self.o.incremental.solver,
                    max_iterations=self.o.closure_solve_iterations,
                )
            )
        self._set_changed = False
        return self.graph.graph.poses()

    def finish(self) -> set[int]:
        """The final solve; returns the loop edges switched off (by the consistency filter
        or by the outlier mechanism)."""
        if self.num_nodes < 2:
            return set()
        self.graph.finish()
        if not self.loop_edges:
            return set()
        g = self.graph.graph
        held_out = self.pairwise_rejected()
        # The outlier mechanism: DCS on every loop, switch off the inconsistent, re-solve.
        g.set_edge_losses(self.loop_edges, RobustKernel.NONE, 1.0)
        s = g.optimize(replace(self.o.incremental.solver, outliers=self.o.final_outliers))
        return held_out | (set(s.rejected_edges) & set(self.loop_edges))

    def poses(self) -> FloatArray:
        return self.graph.graph.poses()


class SessionSlam:
    """One session's front end and back end, fed record by record (:meth:`offer`)."""

    def __init__(self, opts: GraphSlamOptions, sources: Sequence[CandidateSource] | None) -> None:
        self.o = opts
        self.state = SessionState()
        self.selector = KeyframeSelector(opts.keyframes)
        self.sources: list[CandidateSource] = (
            list(sources) if sources is not None else [ProximityCandidates(opts.loops)]
        )
        self.backend = SessionBackEnd(opts.backend)
        self.closures: list[Closure] = []
        self.closure_edges: dict[int, int] = {}  # edge index -> closure index
        self.record_keyframe: list[int] = []
        self.record_offsets: list[FloatArray] = []
        self.last_odo = np.zeros(3)
        self.last_pose = np.zeros(3)
        self.tracking_map: PointMap | None = None
        # The newest keyframe's odometry edge (measurement, information); None at the first.
        self.last_edge: tuple[FloatArray, FloatArray] | None = None
        self.rejected_at: dict[int, int] = {}  # candidate keyframe -> keyframe that rejected it
        self.stats: dict[str, float] = {
            "tracking_failures": 0.0,
            "loop_retries_skipped": 0.0,
            "match_s": 0.0,
            "track_s": 0.0,
            "loop_s": 0.0,
            "backend_s": 0.0,
            "max_keyframe_s": 0.0,
        }

    # -- keyframes

    def offer(self, index: int, rec: LaserRecord) -> None:
        odo = np.asarray(rec.odom_pose, dtype=np.float64)
        st = self.state
        if not self.selector.offer(odo, rec.t_s):
            self._track_record(odo, rec)
            return
        t0 = time.perf_counter()
        pts = _robot_points(rec, self.o)
        normals, valid = (
            scan_normals(pts, self.o.normals)
            if len(pts) >= 3
            else (np.zeros_like(pts), np.zeros(len(pts), bool))
        )
        k = st.num_keyframes
        st.points.append(pts)
        st.normals.append(normals)
        st.valid.append(valid)
        st.times_s.append(rec.t_s)
        st.record_index.append(index)
        st.odometry.append(odo)
        if k == 0:
            st.travel_m.append(0.0)
            st.poses = odo.reshape(1, 3).copy()
            self.backend.add_keyframe(odo, None, None)
            self._keyframe_tracked(odo, odo)
            return
        delta = _between(st.odometry[k - 1], odo)
        prev = st.poses[k - 1]
        guess = _compose(prev, delta)
        z, info = self._track(k, pts, guess, delta)
        st.travel_m.append(st.travel_m[-1] + math.hypot(z[0], z[1]))
        pose = _compose(prev, z)
        st.poses = np.vstack([st.poses, pose])
        self.backend.add_keyframe(pose, z, info)
        self.last_edge = (z, info)
        t1 = time.perf_counter()
        self.stats["match_s"] += t1 - t0
        accepted = self._close_loops(k)
        t2 = time.perf_counter()
        self.stats["loop_s"] += t2 - t1
        self._update(accepted)
        self._keyframe_tracked(odo, st.poses[k])
        t3 = time.perf_counter()
        self.stats["backend_s"] += t3 - t2
        self.stats["max_keyframe_s"] = max(self.stats["max_keyframe_s"], t3 - t0)

    def _keyframe_tracked(self, odo: FloatArray, pose: FloatArray) -> None:
        """A keyframe was added: it is the new reference of the records that follow."""
        self.record_keyframe.append(self.state.num_keyframes - 1)
        self.record_offsets.append(np.zeros(3))
        self.last_odo = odo
        self.last_pose = pose.copy()
        self.tracking_map = self._local_map(self.state.num_keyframes)

    def _track_record(self, odo: FloatArray, rec: LaserRecord) -> None:
        """A record between keyframes: matched against the newest local map, for its pose."""
        st = self.state
        k = st.num_keyframes - 1
        if k < 0:
            self.record_keyframe.append(-1)
            self.record_offsets.append(np.zeros(3))
            return
        t0 = time.perf_counter()
        delta = _between(self.last_odo, odo)
        guess = _compose(self.last_pose, delta)
        pose = guess
        pts = _robot_points(rec, self.o)
        if self.tracking_map is not None and len(pts) >= self.o.icp.min_correspondences:
            m = match_scan(
                self.tracking_map, pts, guess, self.o.icp, guess, self.o.odometry.information(delta)
            )
            if m.ok and m.fitness >= self.o.min_tracking_fitness:
                pose = m.pose
        self.last_odo = odo
        self.last_pose = pose
        self.record_keyframe.append(k)
        self.record_offsets.append(_between(st.poses[k], pose))
        self.stats["track_s"] += time.perf_counter() - t0

    def _local_map(self, k: int) -> PointMap | None:
        st = self.state
        lo = max(0, k - self.o.local_map_keyframes)
        pts, nrm = [], []
        for j in range(lo, k):
            v = st.valid[j]
            pts.append(transform_point(st.poses[j], st.points[j][v]))
            nrm.append(_rotate(st.poses[j, 2], st.normals[j][v]))
        if not pts:
            return None
        p = np.concatenate(pts)
        if len(p) < self.o.icp.min_correspondences:
            return None
        return PointMap(p, np.concatenate(nrm), self.o.map_cell_m)

    def _track(
        self, k: int, pts: FloatArray, guess: FloatArray, delta: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        odo_info = self.o.odometry.information(delta)
        local = self._local_map(k)
        m: ScanMatch | None = None
        if local is not None and len(pts) >= self.o.icp.min_correspondences:
            m = match_scan(local, pts, guess, self.o.icp, guess, odo_info)
        if m is None or not m.ok or m.fitness < self.o.min_tracking_fitness:
            self.stats["tracking_failures"] += 1
            return delta, odo_info
        prev = self.state.poses[k - 1]
        return _between(prev, m.pose), m.information

    # -- loop closures

    def reference_map(self, i: int) -> tuple[FloatArray, FloatArray]:
        """Keyframe i's map: its scan and its neighbours', in i's frame, with normals."""
        st = self.state
        r = self.o.loops.reference_keyframes
        pts, nrm = [], []
        for j in range(max(0, i - r), min(st.num_keyframes, i + r + 1)):
            rel = _between(st.poses[i], st.poses[j])
            v = st.valid[j]
            pts.append(transform_point(rel, st.points[j][v]))
            nrm.append(_rotate(rel[2], st.normals[j][v]))
        return np.concatenate(pts), np.concatenate(nrm)

    def query_scan(self, k: int) -> FloatArray:
        """The newest keyframe k's scan with its predecessors', in k's frame."""
        st = self.state
        first = max(0, k - self.o.loops.query_keyframes)
        frame = st.poses[k]
        parts = [
            transform_point(_between(frame, st.poses[j]), st.points[j]) for j in range(first, k + 1)
        ]
        return np.concatenate(parts)

    def _verify(self, i: int, k: int, source: str) -> tuple[Closure, FloatArray | None]:
        lo = self.o.loops
        st = self.state
        scan = self.query_scan(k)
        ref_pts, ref_nrm = self.reference_map(i)
        guess = _between(st.poses[i], st.poses[k])
        gate = lo.gate_m + lo.gate_per_m * (st.travel_m[k] - st.travel_m[i])
        drift = self.backend.drift_covariance(i, k) if lo.gate_sigma > 0.0 else None
        if drift is not None:
            sigma = math.sqrt(max(0.0, float(np.linalg.eigvalsh(drift[:2, :2])[-1])))
            gate = max(gate, lo.gate_sigma * sigma)
        window = replace(lo.correlative, window_xy_m=min(gate, lo.max_window_m))
        v = verify_place(ref_pts, ref_nrm, scan, guess, window, lo, self.o.map_cell_m, gate)
        return Closure(i, k, v.transform, v.inliers, v.fitness, v.ok, v.reason, source), (
            v.information if v.ok else None
        )

    def _rejected_lately(self, i: int, k: int) -> bool:
        """Was candidate i, or a neighbour sharing its map, rejected too few keyframes ago?"""
        r = self.o.loops.reference_keyframes
        retry = self.o.loops.retry_keyframes
        ago = (k - self.rejected_at.get(j, -retry) for j in range(i - r, i + r + 1))
        return any(0 < a < retry for a in ago)

    def _resting(self, k: int) -> frozenset[int]:
        """Keyframes sharing the map of a candidate rejected fewer than retry keyframes ago."""
        r = self.o.loops.reference_keyframes
        retry = self.o.loops.retry_keyframes
        stale = [j for j, at in self.rejected_at.items() if k - at >= retry]
        for j in stale:
            del self.rejected_at[j]
        return frozenset(
            m for j in self.rejected_at for m in range(max(0, j - r), min(k, j + r + 1))
        )

    def _close_loops(self, k: int) -> bool:
        accepted = False
        tried: set[int] = set()
        self.state.resting = self._resting(k)
        for src in self.sources:
            for i in src.candidates(k, self.state):
                if i in tried or not 0 <= i < k:
                    continue
                tried.add(i)
                if self._rejected_lately(i, k):
                    self.stats["loop_retries_skipped"] += 1
                    continue
                closure, info = self._verify(i, k, src.name)
                self.closures.append(closure)
                if info is None:
                    self.rejected_at[i] = k
                else:
                    e = self.backend.add_loop(i, k, closure.transform, info)
                    self.closure_edges[e] = len(self.closures) - 1
                    accepted = True
        return accepted

    # -- back end

    def _update(self, closed_loop: bool) -> None:
        self.state.poses = self.backend.update(closed_loop)

    def finish(self) -> tuple[FloatArray, list[GraphEdge]]:
        pairwise = self.backend.pairwise_rejected()
        for e in self.backend.finish():
            ci = self.closure_edges[e]
            self.closures[ci] = replace(
                self.closures[ci],
                accepted=False,
                reason=(
                    "inconsistent with the largest set of mutually consistent closures"
                    if e in pairwise
                    else "switched off by the back end (inconsistent with the graph)"
                ),
            )
        g = self.backend.graph.graph
        arrays = g.edges()
        edges = [
            GraphEdge(
                from_kf=int(arrays.from_ids[j]),
                to_kf=int(arrays.to_ids[j]),
                measurement=arrays.measurements[j].copy(),
                information=arrays.information[j].copy(),
                kind="loop" if arrays.is_loop_closure[j] else "odometry",
                active=bool(arrays.active[j]),
            )
            for j in range(len(arrays.from_ids))
        ]
        return g.poses(), edges

    def result(
        self, poses: FloatArray, edges: list[GraphEdge], runtime_s: float, log_duration_s: float
    ) -> GraphSlamResult:
        """The session's result from the poses and edges :meth:`finish` returned."""
        st = self.state
        return GraphSlamResult(
            keyframe_times_s=np.asarray(st.times_s, dtype=np.float64),
            keyframe_record_index=np.asarray(st.record_index, dtype=np.int64),
            poses=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
            odometry_poses=np.asarray(st.odometry, dtype=np.float64).reshape(-1, 3),
            keyframe_points=list(st.points),
            edges=edges,
            closures=self.closures,
            runtime_s=runtime_s,
            log_duration_s=log_duration_s,
            stats=dict(self.stats),
            record_keyframe=np.asarray(self.record_keyframe, dtype=np.int64),
            record_offsets=np.asarray(self.record_offsets, dtype=np.float64).reshape(-1, 3),
        )


def run_graph_slam(
    log: LaserLog,
    options: GraphSlamOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    candidate_sources: Sequence[CandidateSource] | None = None,
) -> GraphSlamResult:
    """Builds and optimizes the keyframe graph of one session.

    ``candidate_sources`` propose loop-closure candidates (default: proximity in the current
    estimate only); every candidate is verified the same way. ``progress(done, total)`` is
    called every few records.
    """
    opts = options or GraphSlamOptions()
    opts.validate()
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    session = SessionSlam(opts, candidate_sources)
    n = len(log.records)
    step = max(1, n // 200)
    for i, rec in enumerate(log.records):
        session.offer(i, rec)
        if progress is not None and (i % step == 0 or i == n - 1):
            progress(i + 1, n)
    t_fin = time.perf_counter()
    poses, edges = session.finish()
    session.stats["final_solve_s"] = time.perf_counter() - t_fin
    # CPU time beside the wall time: on a shared machine the wall time overstates the cost.
    session.stats["cpu_s"] = time.process_time() - cpu0
    return session.result(poses, edges, time.perf_counter() - t0, log.duration_s)
