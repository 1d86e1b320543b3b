"""Multi-session laser graph SLAM: sessions in unknown frames, joined by verified closures.

Every session (a log, a time slice of one, or one robot) runs the single-session pipeline
(:class:`~cslam_hil.graphslam.pipeline.SessionSlam`) in its own frame. For each new keyframe
(docs/multi-session.md):

1. Its place descriptor, a 2D Scan Context of the keyframe's submap (its scan and its
   predecessors' placed by the session's estimate, a wider view than one 180-degree scan),
   queries the descriptor databases of the sessions it is not joined with (top k). A
   session already joined is searched by proximity in the joint frame instead.
2. Each candidate is verified by the scan matcher (:func:`~cslam_hil.graphslam.pipeline.
   verify_place`): a correlative search around the descriptor's heading, ICP, and every test
   of a single-session closure.
3. Accepted closures meet one pairwise consistency filter whose chains are the sessions'
   odometry: between two sessions only the largest set of closures that agree on the
   sessions' relative frame is believed.
4. Two groups (sessions already joined) are joined once ``loops_to_join`` believed closures
   between two of their sessions, taken at distinct places, agree; the joint graph (every
   session's graph and the closures between them) is optimized once ``loops_to_optimize``
   closures link the group, and again as more arrive.

A session never joined is its own component in its own frame.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis.metrics import align_rigid_2d
from cslam_hil.core import se2
from cslam_hil.core.loop_consistency import ConsistencyOptions, LoopConsistencyFilter
from cslam_hil.core.place_recognition import (
    RetrievalOptions,
    ScanContextDatabase,
    ScanContextOptions,
    make_scan_context,
)
from cslam_hil.core.pose_graph import (
    EdgeKind,
    PoseGraph,
    PoseGraphOptions,
    RobustKernel,
)
from cslam_hil.graphslam.pipeline import (
    GraphSlamOptions,
    SessionSlam,
    verify_place,
)
from cslam_hil.graphslam.result import GraphEdge, GraphSlamResult
from cslam_hil.graphslam.sources import LaserLog

__all__ = [
    "InterClosure",
    "JoinEvent",
    "MultiSessionOptions",
    "MultiSessionResult",
    "WrongClosureInjection",
    "move_log",
    "random_frames",
    "run_multi_session",
    "split_log",
]

FloatArray = npt.NDArray[np.float64]

Schedule = Literal["time", "sequence"]


# ---------------------------------------------------------------------------- sessions


def split_log(log: LaserLog, parts: int) -> list[LaserLog]:
    """``log`` cut into ``parts`` sessions of equal duration (by the records' times)."""
    if parts < 1:
        raise ValueError(f"parts must be >= 1, got {parts}")
    if len(log.records) < 2 * parts:
        raise ValueError(f"{len(log.records)} records cannot make {parts} sessions")
    t = np.array([r.t_s for r in log.records])
    edges = np.linspace(t[0], t[-1], parts + 1)
    cut = np.searchsorted(t, edges[1:-1], side="left").tolist()
    bounds = [0, *cut, len(log.records)]
    return [
        replace(log, records=log.records[a:b], issues=[] if i else log.issues)
        for i, (a, b) in enumerate(itertools.pairwise(bounds))
    ]


def move_log(log: LaserLog, transform: npt.ArrayLike) -> LaserLog:
    """The log with its odometry expressed in another frame: ``transform (+) odom`` for every
    record, so that nothing of the original frame is left to the pipeline."""
    t = np.asarray(transform, dtype=np.float64)
    if log.records:
        moved = se2.compose(
            np.broadcast_to(t, (len(log.records), 3)),
            np.array([r.odom_pose for r in log.records], dtype=np.float64),
        )
    else:
        moved = np.zeros((0, 3))
    records = [
        replace(r, odom_pose=(float(p[0]), float(p[1]), float(p[2])))
        for r, p in zip(log.records, moved, strict=True)
    ]
    return replace(log, records=records)


def random_frames(count: int, seed: int, max_offset_m: float = 100.0) -> FloatArray:
    """``count`` rigid transforms, offsets uniform within +- ``max_offset_m``, any yaw."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-max_offset_m, max_offset_m, size=(count, 2))
    yaw = rng.uniform(-math.pi, math.pi, size=(count, 1))
    return np.hstack([xy, yaw])


# ---------------------------------------------------------------------------- options


@dataclass(frozen=True)
class MultiSessionOptions:
    """The multi-session layer's parameters; each session runs with ``session``."""

    session: GraphSlamOptions = field(default_factory=GraphSlamOptions)
    # Believed closures, at distinct places, that join two sessions. Pairwise consistency
    # means a wrong closure can join only with loops_to_join - 1 others that agree with it
    # by chance; 3 asks for two such coincidences, while a single look-alike place (seen
    # by consecutive keyframes) counts once thanks to join_spread_m.
    loops_to_join: int = 3
    # Closures count as distinct views when, in both sessions, their keyframes are at least
    # this far apart or this far turned (a 180-degree scanner turned by 30 degrees sees a
    # sixth of its view anew).
    join_spread_m: float = 1.0
    join_spread_rad: float = 0.5
    # The joint graph is optimized once this many believed closures link the group, and
    # again each time their number has doubled (a bounded number of joint solves).
    loops_to_optimize: int = 3
    # Descriptor: the Scan Context of the keyframe with this many predecessors.
    submap_keyframes: int = 10
    scan_context: ScanContextOptions = field(default_factory=ScanContextOptions)
    retrieval_k: int = 5  # candidates per query and other session
    max_descriptor_distance: float = 0.7  # candidates farther are not verified
    # A query's verified candidates must place it within this of each other (a radian of
    # heading counting 5 m), or the place is a look-alike and none is believed.
    unique_place_m: float = 1.0
    # Verification window around the descriptor's guess (no translation, its heading).
    window_xy_m: float = 2.5
    window_theta_rad: float = 0.3
    # Joined sessions: candidates within this of the keyframe in the joint frame, plus the
    # session loops' gate_per_m for every metre either session travelled from a keyframe
    # tied by a believed inter-session closure (at most loops.max_search_radius_m).
    proximity_radius_m: float = 3.0
    proximity_candidates: int = 2
    # ... searched at every this many keyframes only: once joined, closures refine the
    # joint graph, and one per few metres is plenty.
    proximity_every: int = 3
    # A candidate rejected for a session is not verified again within this many keyframes.
    retry_keyframes: int = 3
    consistency: ConsistencyOptions = field(default_factory=ConsistencyOptions)
    consistency_odometry_scale: float = 8.0  # as the single-session back end's
    schedule: Schedule = "time"
    joint_solve_iterations: int = 20  # online joint solves; the final one converges

    def validate(self) -> None:
        self.session.validate()
        self.scan_context.validate()
        self.consistency.validate()
        if self.loops_to_join < 1 or self.loops_to_optimize < 1:
            raise ValueError("loops_to_join and loops_to_optimize must be >= 1")
        if self.submap_keyframes < 0 or self.retrieval_k < 1 or self.proximity_candidates < 0:
            raise ValueError(
                "submap_keyframes >= 0, retrieval_k >= 1, proximity_candidates >= 0 required"
            )
        for name in ("join_spread_m", "join_spread_rad", "window_theta_rad"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"MultiSessionOptions.{name} must be >= 0")
        for name in (
            "window_xy_m",
            "proximity_radius_m",
            "consistency_odometry_scale",
            "unique_place_m",
        ):
            v = getattr(self, name)
            if not (v > 0.0 and math.isfinite(v)):
                raise ValueError(f"MultiSessionOptions.{name} must be finite and > 0")
        if not 0.0 <= self.max_descriptor_distance <= 1.0:
            raise ValueError("MultiSessionOptions.max_descriptor_distance must be in [0, 1]")
        if min(self.retry_keyframes, self.joint_solve_iterations, self.proximity_every) < 1:
            raise ValueError(
                "retry_keyframes, joint_solve_iterations and proximity_every must be >= 1"
            )
        if self.schedule not in ("time", "sequence"):
            raise ValueError(f"schedule must be 'time' or 'sequence', got {self.schedule!r}")


@dataclass(frozen=True)
class WrongClosureInjection:
    """Look-alike places, simulated: at ``fraction`` of the inter-session candidates, instead
    of verifying it, an accepted closure from the query keyframe to a keyframe drawn
    uniformly from the candidate's session, with a random transform (translation within +-
    ``max_offset_m``, any heading) and a real closure's information. Tagged ``injected``."""

    fraction: float = 0.1
    seed: int = 11
    max_offset_m: float = 2.0

    def validate(self) -> None:
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"fraction must be in [0, 1], got {self.fraction}")
        if not self.max_offset_m >= 0.0:
            raise ValueError("max_offset_m must be >= 0")


# ---------------------------------------------------------------------------- results


@dataclass(frozen=True)
class InterClosure:
    """One inter-session closure attempt: ``transform`` is the pose of ``to_session``'s
    keyframe ``to_kf`` in the frame of ``from_session``'s keyframe ``from_kf``."""

    from_session: int
    from_kf: int
    to_session: int
    to_kf: int  # the querying (newest) keyframe
    t_s: float  # the query keyframe's time
    transform: FloatArray
    inliers: int
    fitness: float
    accepted: bool  # verified (believed or not by the consistency filter: ``believed``)
    reason: str
    source: str  # "scan-context", "proximity" or "injected"
    descriptor_distance: float = math.nan
    believed: bool = False  # in the largest consistent set at the end
    optimized: FloatArray | None = None  # the same transform in the final joint graph


@dataclass(frozen=True)
class JoinEvent:
    t_s: float  # time of the keyframe whose closure completed the join
    groups: tuple[tuple[int, ...], tuple[int, ...]]  # the two groups' sessions
    via: tuple[int, int]  # the two sessions the closures link
    closures: int  # believed closures between them at that moment
    keyframes: tuple[int, ...]  # every session's keyframe count at that moment
    frame: FloatArray  # via[1]'s frame in via[0]'s, from the closures


@dataclass(frozen=True)
class MultiSessionResult:
    """Per session its result with poses in its component's frame (that of the component's
    lowest session), the component of each session, and the closures between sessions."""

    sessions: list[GraphSlamResult]
    logs: list[LaserLog]
    component: list[int]  # session -> its component's lowest session
    closures: list[InterClosure]
    joins: list[JoinEvent]
    joint_edges: dict[int, list[tuple[int, int, GraphEdge]]]  # component -> inter edges
    runtime_s: float
    stats: dict[str, float]

    def components(self) -> dict[int, list[int]]:
        out: dict[int, list[int]] = {}
        for s, c in enumerate(self.component):
            out.setdefault(c, []).append(s)
        return out

    def joined_keyframes(self) -> list[int | None]:
        """Per session, its keyframes from its start until it was first joined (None:
        never joined)."""
        out: list[int | None] = [None] * len(self.sessions)
        for e in self.joins:
            for s in (*e.groups[0], *e.groups[1]):
                if out[s] is None:
                    out[s] = e.keyframes[s]
        return out


# ---------------------------------------------------------------------------- the layer


def _mean_pose(poses: FloatArray) -> FloatArray:
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    th = math.atan2(float(np.sin(p[:, 2]).mean()), float(np.cos(p[:, 2]).mean()))
    return np.array([p[:, 0].mean(), p[:, 1].mean(), th])


def _align(source: FloatArray, target: FloatArray) -> FloatArray:
    """The rigid transform T minimizing sum |T (+) source_i - target_i|^2 over positions
    (one pose: the transform between the two)."""
    if len(source) < 2:
        return se2.compose(target[0], se2.inverse(source[0]))
    fit = align_rigid_2d(source[:, :2], target[:, :2])
    return np.array([fit.translation_m[0], fit.translation_m[1], fit.yaw_rad])


class _Multi:
    def __init__(
        self,
        logs: Sequence[LaserLog],
        opts: MultiSessionOptions,
        inject: WrongClosureInjection | None,
    ) -> None:
        self.o = opts
        self.logs = list(logs)
        n = len(self.logs)
        self.sessions = [SessionSlam(opts.session, None) for _ in range(n)]
        retrieval = RetrievalOptions(k=opts.retrieval_k, exclude_recent_keyframes=0)
        self.dbs = [ScanContextDatabase(opts.scan_context, retrieval) for _ in range(n)]
        self.filter = LoopConsistencyFilter(opts.consistency)
        self.chain: list[int] = [-1] * n  # session -> filter chain (created at keyframe 0)
        self.closures: list[InterClosure] = []
        self.filter_closure: list[int] = []  # filter closure -> index in self.closures
        self.info: list[FloatArray] = []  # filter closure -> its information
        self.parent = list(range(n))  # union-find over sessions
        self.frame = [np.zeros(3) for _ in range(n)]  # session frame in its group's
        self.optimized_at: dict[int, int] = {}  # group root -> closures at its last solve
        self.joins: list[JoinEvent] = []
        self.anchors: dict[int, set[int]] = {}  # session -> keyframes in believed closures
        self.rejected_at: dict[tuple[int, int, int], int] = {}  # (query s, t, kf) -> k
        self.inject = inject
        self.rng = np.random.default_rng(inject.seed if inject else 0)
        self.stats: dict[str, float] = {
            "descriptor_queries": 0.0,
            "descriptor_candidates": 0.0,
            "descriptor_verified": 0.0,
            "descriptor_accepted": 0.0,
            "proximity_verified": 0.0,
            "proximity_accepted": 0.0,
            "injected": 0.0,
            "joint_solves": 0.0,
            "inter_s": 0.0,
        }
        self.keyframe_s: list[float] = []

    # -- groups

    def root(self, s: int) -> int:
        while self.parent[s] != s:
            s = self.parent[s]
        return s

    def members(self, root: int) -> list[int]:
        return [s for s in range(len(self.sessions)) if self.root(s) == root]

    # -- schedule

    def order(self) -> list[tuple[int, int]]:
        """(session, record) in processing order."""
        pairs = [(s, i) for s, log in enumerate(self.logs) for i in range(len(log.records))]
        if self.o.schedule == "sequence":
            return pairs
        t0 = [log.records[0].t_s if log.records else 0.0 for log in self.logs]
        # Robots running at once: every session's clock from its own start.
        return sorted(pairs, key=lambda p: (self.logs[p[0]].records[p[1]].t_s - t0[p[0]], p[0]))

    # -- per keyframe

    def step(self, s: int, i: int) -> None:
        sess = self.sessions[s]
        before = sess.state.num_keyframes
        t0 = time.perf_counter()
        sess.offer(i, self.logs[s].records[i])
        k = sess.state.num_keyframes - 1
        if k < before:
            return
        if k == 0:
            self.chain[s] = self.filter.add_chain(sess.state.poses[0])
        else:
            assert sess.last_edge is not None
            z, info = sess.last_edge
            self.filter.add_odometry(self.chain[s], z, info / self.o.consistency_odometry_scale)
        t1 = time.perf_counter()
        context = make_scan_context(self._submap(s, k).T, self.o.scan_context)
        for t in range(len(self.sessions)):
            if t == s or self.sessions[t].state.num_keyframes == 0:
                continue
            # The descriptors keep searching after a join: far from the closures that tied
            # them the joint frame carries both sessions' drift, which proximity cannot see
            # through, while a descriptor does not depend on any frame.
            if self.root(t) == self.root(s) and k % self.o.proximity_every == 0:
                self._proximity(s, k, t)
            self._descriptor(s, k, t, context)
        stamp = int(sess.state.times_s[k] * 1e9)
        self.dbs[s].add(k, stamp, context)
        t2 = time.perf_counter()
        self.stats["inter_s"] += t2 - t1
        self.keyframe_s.append(t2 - t0)

    def _submap(self, s: int, k: int) -> FloatArray:
        st = self.sessions[s].state
        first = max(0, k - self.o.submap_keyframes)
        frame = st.poses[k]
        parts = [
            se2.transform_point(se2.between(frame, st.poses[j]), st.points[j])
            for j in range(first, k + 1)
        ]
        return np.ascontiguousarray(np.concatenate(parts))

    def _descriptor(self, s: int, k: int, t: int, context: object) -> None:
        self.stats["descriptor_queries"] += 1
        stamp = int(self.sessions[s].state.times_s[k] * 1e9)
        sectors = self.o.scan_context.num_sectors
        verified: list[tuple[int, FloatArray]] = []
        for cand in self.dbs[t].query(context, stamp):  # type: ignore[arg-type]
            self.stats["descriptor_candidates"] += 1
            if cand.distance > self.o.max_descriptor_distance:
                continue
            i = int(cand.keyframe_id)
            if self._resting(s, t, i, k):
                continue
            if self.inject is not None and self.rng.random() < self.inject.fraction:
                self._inject(s, k, t)
                continue
            # The shift turns the candidate's context onto the query's: minus the query
            # keyframe's heading in the candidate's frame, to one sector.
            yaw = -2.0 * math.pi * int(cand.shift) / sectors
            guess = np.array([0.0, 0.0, float(se2.wrap_angle(yaw))])
            window = replace(
                self.o.session.loops.correlative,
                window_xy_m=self.o.window_xy_m,
                window_theta_rad=self.o.window_theta_rad,
            )
            self.stats["descriptor_verified"] += 1
            v = self._verify(s, k, t, i, guess, window, "scan-context", float(cand.distance))
            if v is not None:
                verified.append(v)
        if not verified:
            return
        # Without a prior the query's place must be unique: candidates verified at distinct
        # places of the other session (the query's pose in its frame differs) mean a
        # look-alike, and none of them is believed.
        t_poses = self.sessions[t].state.poses
        where = [
            se2.compose(t_poses[self.closures[ci].from_kf], self.closures[ci].transform)
            for ci, _ in verified
        ]
        spread = max(
            max(math.hypot(*(a[:2] - b[:2])), abs(float(se2.wrap_angle(a[2] - b[2]))) * 5.0)
            for a in where
            for b in where
        )
        if spread > self.o.unique_place_m:
            for ci, _ in verified:
                c = self.closures[ci]
                self.closures[ci] = replace(
                    c, accepted=False, reason=f"ambiguous: verified at places {spread:.1f} m apart"
                )
                self.rejected_at[(s, t, c.from_kf)] = k
            return
        for ci, info in verified:
            self.stats["descriptor_accepted"] += 1
            self._believe(ci, info)

    def _anchor_travel(self, x: int) -> FloatArray:
        """Per keyframe of session x, the path length to the nearest keyframe of x that a
        believed inter-session closure holds (inf without any): how far the joint frame has
        been carried by x's odometry alone."""
        travel = np.asarray(self.sessions[x].state.travel_m)
        anchors = self.anchors.get(x)
        if not anchors:
            return np.full(travel.shape, math.inf)
        at = travel[np.fromiter(anchors, dtype=np.int64)]
        return np.asarray(np.abs(travel[:, None] - at[None, :]).min(axis=1), dtype=np.float64)

    def _proximity(self, s: int, k: int, t: int) -> None:
        """Candidates near the keyframe in the joint frame (the two sessions are joined).

        As within a session, the search radius and the verification window grow with the
        drift the guess may carry: here the path each session travelled from the nearest
        keyframe a believed inter-session closure ties into the joint frame."""
        lo = self.o.session.loops
        st, tt = self.sessions[s].state, self.sessions[t].state
        me = se2.compose(self.frame[s], st.poses[k])
        theirs = se2.compose(np.broadcast_to(self.frame[t], tt.poses.shape), tt.poses)
        d = np.hypot(*(theirs[:, :2] - me[:2]).T)
        carried = self._anchor_travel(s)[k] + self._anchor_travel(t)
        radius = np.minimum(
            self.o.proximity_radius_m + lo.gate_per_m * carried, lo.max_search_radius_m
        )
        near = np.flatnonzero(d <= radius)
        picked: list[int] = []
        r = lo.reference_keyframes
        for i in near[np.argsort(d[near])]:
            if all(abs(int(i) - j) > 2 * r for j in picked) and not self._resting(s, t, int(i), k):
                picked.append(int(i))
            if len(picked) >= self.o.proximity_candidates:
                break
        for i in picked:
            gate = min(lo.gate_m + lo.gate_per_m * float(carried[i]), lo.max_window_m)
            window = replace(lo.correlative, window_xy_m=gate)
            guess = se2.between(theirs[i], me)
            self.stats["proximity_verified"] += 1
            v = self._verify(s, k, t, i, guess, window, "proximity", math.nan)
            if v is not None:
                self.stats["proximity_accepted"] += 1
                self._believe(v[0], v[1])

    def _resting(self, s: int, t: int, i: int, k: int) -> bool:
        r = self.o.session.loops.reference_keyframes
        for j in range(i - r, i + r + 1):
            at = self.rejected_at.get((s, t, j))
            if at is not None and 0 < k - at < self.o.retry_keyframes:
                return True
        return False

    def _verify(
        self,
        s: int,
        k: int,
        t: int,
        i: int,
        guess: FloatArray,
        window: object,
        source: str,
        distance: float,
    ) -> tuple[int, FloatArray] | None:
        """Verifies candidate keyframe i of session t for keyframe k of session s; records
        the attempt and returns (its index, its information) when it passes."""
        qs, ts = self.sessions[s], self.sessions[t]
        ref_pts, ref_nrm = ts.reference_map(i)
        v = verify_place(
            ref_pts,
            ref_nrm,
            qs.query_scan(k),
            guess,
            window,  # type: ignore[arg-type]
            self.o.session.loops,
            self.o.session.map_cell_m,
        )
        c = InterClosure(
            t, i, s, k, qs.state.times_s[k], v.transform, v.inliers, v.fitness, v.ok,
            v.reason, source, distance,
        )  # fmt: skip
        self.closures.append(c)
        if not v.ok:
            self.rejected_at[(s, t, i)] = k
            return None
        return len(self.closures) - 1, v.information

    def _inject(self, s: int, k: int, t: int) -> None:
        o = self.inject
        assert o is not None
        i = int(self.rng.integers(0, self.sessions[t].state.num_keyframes))
        z = np.array(
            [
                self.rng.uniform(-o.max_offset_m, o.max_offset_m),
                self.rng.uniform(-o.max_offset_m, o.max_offset_m),
                self.rng.uniform(-math.pi, math.pi),
            ]
        )
        real = list(self.info) or [np.diag([400.0, 400.0, 4000.0])]
        info = real[int(self.rng.integers(len(real)))]
        c = InterClosure(
            t, i, s, k, self.sessions[s].state.times_s[k], z, 0, 0.0, True, "injected",
            "injected",
        )  # fmt: skip
        self.closures.append(c)
        self.stats["injected"] += 1
        self._believe(len(self.closures) - 1, info)

    # -- consistency, joining, the joint graph

    def _believe(self, ci: int, info: FloatArray) -> None:
        c = self.closures[ci]
        self.filter_closure.append(ci)
        self.info.append(np.asarray(info, dtype=np.float64))
        self.filter.add_closure(
            self.chain[c.from_session],
            c.from_kf,
            self.chain[c.to_session],
            c.to_kf,
            c.transform,
            info,
        )
        self.anchors = {}
        for f, cj in enumerate(self.filter_closure):
            if self.filter.accepted(f):
                cc = self.closures[cj]
                self.anchors.setdefault(cc.from_session, set()).add(cc.from_kf)
                self.anchors.setdefault(cc.to_session, set()).add(cc.to_kf)
        a, b = self.root(c.from_session), self.root(c.to_session)
        if a != b:
            self._try_join(c.from_session, c.to_session, c.t_s)
        else:
            self._maybe_optimize(a)

    def _believed_between(self, p: int, q: int) -> list[int]:
        """Filter closures between sessions p and q (either way) in the consistent set."""
        out = []
        for f, ci in enumerate(self.filter_closure):
            c = self.closures[ci]
            if {c.from_session, c.to_session} == {p, q} and self.filter.accepted(f):
                out.append(f)
        return out

    def _distinct(self, fs: list[int]) -> list[int]:
        """A greedy subset of closures that are pairwise distinct views: in both sessions
        their keyframes differ by join_spread_m in position or join_spread_rad in heading."""
        o = self.o

        def apart(sess: int, i: int, j: int) -> bool:
            p = self.sessions[sess].state.poses
            d = math.hypot(*(p[i, :2] - p[j, :2]))
            return d >= o.join_spread_m or abs(float(se2.wrap_angle(p[i, 2] - p[j, 2]))) >= (
                o.join_spread_rad
            )

        picked: list[InterClosure] = []
        keep = []
        for f in fs:
            c = self.closures[self.filter_closure[f]]
            ends = {c.from_session: c.from_kf, c.to_session: c.to_kf}
            if all(
                apart(c.from_session, ends[c.from_session], {p.from_session: p.from_kf,
                      p.to_session: p.to_kf}[c.from_session])
                and apart(c.to_session, ends[c.to_session], {p.from_session: p.from_kf,
                          p.to_session: p.to_kf}[c.to_session])
                for p in picked
            ):  # fmt: skip
                picked.append(c)
                keep.append(f)
        return keep

    def _relative_frame(self, p: int, q: int, fs: list[int]) -> FloatArray:
        """q's session frame in p's, averaged over the closures ``fs`` between them."""
        cands = []
        for f in fs:
            c = self.closures[self.filter_closure[f]]
            pf = self.sessions[c.from_session].state.poses[c.from_kf]
            pt = self.sessions[c.to_session].state.poses[c.to_kf]
            g = se2.compose(se2.compose(pf, c.transform), se2.inverse(pt))  # to's in from's
            cands.append(g if c.from_session == p else se2.inverse(g))
        return _mean_pose(np.asarray(cands))

    def _try_join(self, p: int, q: int, t_s: float) -> None:
        fs = self._believed_between(p, q)
        distinct = self._distinct(fs)
        if len(distinct) < self.o.loops_to_join:
            return
        a, b = self.root(p), self.root(q)
        if b < a:  # the lower session's frame stays
            p, q, a, b = q, p, b, a
        g_pq = self._relative_frame(p, q, distinct)
        groups = (tuple(self.members(a)), tuple(self.members(b)))
        # Every session x of q's group: F_x <- F_p (+) G_pq (+) F_q^-1 (+) F_x.
        lift = se2.compose(se2.compose(self.frame[p], g_pq), se2.inverse(self.frame[q]))
        for x in groups[1]:
            self.frame[x] = se2.compose(lift, self.frame[x])
            self.parent[x] = a
        self.joins.append(
            JoinEvent(
                t_s=float(t_s),
                groups=groups,
                via=(p, q),
                closures=len(fs),
                keyframes=tuple(x.state.num_keyframes for x in self.sessions),
                frame=g_pq,
            )
        )
        self._maybe_optimize(a, force=len(fs) >= self.o.loops_to_optimize)

    def _group_closures(self, root: int) -> list[int]:
        members = set(self.members(root))
        return [
            f
            for f, ci in enumerate(self.filter_closure)
            if self.filter.accepted(f)
            and self.closures[ci].from_session in members
            and self.closures[ci].to_session in members
            and self.closures[ci].from_session != self.closures[ci].to_session
        ]

    def _maybe_optimize(self, root: int, force: bool = False) -> None:
        n = len(self._group_closures(root))
        last = self.optimized_at.get(root, 0)
        if n < self.o.loops_to_optimize or (not force and n < 2 * last):
            return
        self.optimized_at[root] = n
        poses = [x.state.poses for x in self.sessions]
        edges = [self._session_edges(x) for x in range(len(self.sessions))]
        joint, _, _ = self._joint_solve(root, poses, edges, final=False)
        for x, p in joint.items():
            self.frame[x] = _align(poses[x], p)
        self.stats["joint_solves"] += 1

    def _session_edges(self, x: int) -> list[GraphEdge]:
        g = self.sessions[x].backend.graph.graph
        a = g.edges()
        return [
            GraphEdge(
                int(a.from_ids[j]),
                int(a.to_ids[j]),
                a.measurements[j].copy(),
                a.information[j].copy(),
                "loop" if a.is_loop_closure[j] else "odometry",
                bool(a.active[j]),
            )
            for j in range(len(a.from_ids))
        ]

    def _joint_solve(
        self,
        root: int,
        poses: list[FloatArray],
        edges: list[list[GraphEdge]],
        final: bool,
    ) -> tuple[dict[int, FloatArray], list[tuple[int, int, GraphEdge]], set[int]]:
        """Optimizes the group's joint graph from each session's poses in its own frame;
        returns the poses in the group frame, the inter-session edges (with the sessions
        they link; inactive when switched off) and the filter closures switched off."""
        members = self.members(root)
        offset: dict[int, int] = {}
        n = 0
        g = PoseGraph(2)
        for x in members:
            offset[x] = n
            m = len(poses[x])
            g.add_nodes(
                np.arange(n, n + m),
                se2.compose(np.broadcast_to(self.frame[x], (m, 3)), poses[x]),
            )
            n += m
        g.set_fixed(offset[members[0]])
        loops = []
        for x in members:
            for e in edges[x]:
                if not e.active:
                    continue
                j = g.add_edge(
                    offset[x] + e.from_kf,
                    offset[x] + e.to_kf,
                    e.measurement,
                    e.information,
                    kind=EdgeKind.LOOP_CLOSURE if e.kind == "loop" else EdgeKind.ODOMETRY,
                )
                if e.kind == "loop":
                    loops.append(j)
        inter_edges: dict[int, int] = {}
        for f in self._group_closures(root):
            c = self.closures[self.filter_closure[f]]
            j = g.add_edge(
                offset[c.from_session] + c.from_kf,
                offset[c.to_session] + c.to_kf,
                c.transform,
                self.info[f],
                kind=EdgeKind.LOOP_CLOSURE,
            )
            loops.append(j)
            inter_edges[j] = f
        be = self.o.session.backend
        if final:
            g.set_edge_losses(loops, RobustKernel.NONE, 1.0)
            s = g.optimize(PoseGraphOptions(outliers=be.final_outliers))
            off = {inter_edges[j] for j in s.rejected_edges if j in inter_edges}
        else:
            g.set_edge_losses(loops, RobustKernel.HUBER, be.loop_huber_width)
            g.optimize(PoseGraphOptions(max_iterations=self.o.joint_solve_iterations))
            off = set()
        inter = []
        for f in inter_edges.values():
            c = self.closures[self.filter_closure[f]]
            e = GraphEdge(c.from_kf, c.to_kf, c.transform, self.info[f], "loop", f not in off)
            inter.append((c.from_session, c.to_session, e))
        out = g.poses()
        joint = {x: out[offset[x] : offset[x] + len(poses[x])] for x in members}
        return joint, inter, off

    def finish(self, t0: float) -> MultiSessionResult:
        n = len(self.sessions)
        finished = [x.finish() for x in self.sessions]
        poses = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p, _ in finished]
        edges = [e for _, e in finished]
        results: list[GraphSlamResult | None] = [None] * n
        joint_edges: dict[int, list[tuple[int, int, GraphEdge]]] = {}
        switched: set[int] = set()
        final_poses: dict[int, FloatArray] = {}
        for root in sorted({self.root(x) for x in range(n)}):
            members = self.members(root)
            if len(members) > 1:
                joint, inter, off = self._joint_solve(root, poses, edges, final=True)
                switched |= off
                joint_edges[root] = inter
                final_poses.update(joint)
            else:
                final_poses[root] = poses[root]
        closures = list(self.closures)
        for f, ci in enumerate(self.filter_closure):
            c = closures[ci]
            believed = self.filter.accepted(f) and f not in switched
            opt = None
            if self.root(c.from_session) == self.root(c.to_session):
                opt = se2.between(
                    final_poses[c.from_session][c.from_kf], final_poses[c.to_session][c.to_kf]
                )
            closures[ci] = replace(c, believed=believed, optimized=opt)
        for x in range(n):
            sess = self.sessions[x]
            results[x] = sess.result(
                final_poses[x], edges[x], time.perf_counter() - t0, self.logs[x].duration_s
            )
        stats = dict(self.stats)
        if self.keyframe_s:
            ks = np.asarray(self.keyframe_s)
            stats["keyframe_median_s"] = float(np.median(ks))
            stats["keyframe_p99_s"] = float(np.percentile(ks, 99))
        # The Scan Context databases: per keyframe its float cells and ring key, the ring key
        # again in the database's matrix, its id and stamp.
        sc = self.o.scan_context
        per_keyframe = 4 * (sc.num_rings * sc.num_sectors + 2 * sc.num_rings) + 16
        stats["descriptor_bytes"] = float(sum(len(db) for db in self.dbs) * per_keyframe)
        return MultiSessionResult(
            sessions=[r for r in results if r is not None],
            logs=self.logs,
            component=[self.root(x) for x in range(n)],
            closures=closures,
            joins=list(self.joins),
            joint_edges=joint_edges,
            runtime_s=time.perf_counter() - t0,
            stats=stats,
        )


def run_multi_session(
    logs: Sequence[LaserLog],
    options: MultiSessionOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    inject: WrongClosureInjection | None = None,
) -> MultiSessionResult:
    """Builds every session's graph, closes loops between sessions and joins them.

    ``inject`` adds simulated look-alike closures at the joining stage (tests, benches).
    """
    if not logs:
        raise ValueError("no sessions")
    opts = options or MultiSessionOptions()
    opts.validate()
    if inject is not None:
        inject.validate()
    t0 = time.perf_counter()
    m = _Multi(logs, opts, inject)
    order = m.order()
    step = max(1, len(order) // 200)
    for j, (s, i) in enumerate(order):
        m.step(s, i)
        if progress is not None and (j % step == 0 or j == len(order) - 1):
            progress(j + 1, len(order))
    return m.finish(t0)
