"""Pose-graph optimization from the C++ core (``cpp/include/cslam/pose_graph.h``).

SE(2) graphs take poses as rows ``(x_m, y_m, psi_rad)``; SE(3) graphs as rows
``(x_m, y_m, z_m, qx, qy, qz, qw)`` (g2o's order, quaternion last and normalized on the way
in). Information matrices are in the tangent order of the core: ``(v_x, v_y, omega)`` for
SE(2) and ``(v_x, v_y, v_z, omega_x, omega_y, omega_z)`` for SE(3), translation first, as
g2o files store them.

The error is GTSAM's graph error ``0.5 * sum r^T Omega r`` with
``r = Log(Z^-1 X_i^-1 X_j)``; :meth:`PoseGraph.optimize` runs Levenberg-Marquardt on Ceres
(sparse normal Cholesky, CHOLMOD) with the GIL released.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cslam_hil import _core

__all__ = [
    "EdgeArrays",
    "EdgeKind",
    "GraphFormat",
    "GraphParseError",
    "IncrementalOptions",
    "IncrementalPoseGraph",
    "IncrementalUpdate",
    "InitMode",
    "LinearSolver",
    "LoadedGraph",
    "MergedGraph",
    "Ordering",
    "OutlierOptions",
    "PoseGraph",
    "PoseGraphOptions",
    "PoseGraphSummary",
    "RobustKernel",
    "SessionSummary",
    "SolveProfile",
    "SparseLibrary",
    "node_label",
    "parse_pose_graph",
    "read_pose_graph",
    "read_pose_graph_sessions",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Raised for a malformed line of a g2o/TORO file; a ``ValueError`` whose message starts
#: with ``line N:``.
GraphParseError = _core.GraphParseError


class RobustKernel(enum.IntEnum):
    """Per-edge kernel; ``width`` is the whitened residual norm (Huber, Cauchy) or DCS Phi."""

    NONE = 0
    HUBER = 1
    CAUCHY = 2
    DCS = 3


class EdgeKind(enum.IntEnum):
    """AUTO: odometry for consecutive ids, loop closure otherwise."""

    AUTO = 0
    ODOMETRY = 1
    LOOP_CLOSURE = 2


class LinearSolver(enum.IntEnum):
    SPARSE_NORMAL_CHOLESKY = 0
    DENSE_NORMAL_CHOLESKY = 1
    CONJUGATE_GRADIENTS = 2


class SparseLibrary(enum.IntEnum):
    SUITE_SPARSE = 0
    EIGEN_SPARSE = 1


class Ordering(enum.IntEnum):
    """Fill-reducing node ordering of the sparse Cholesky (SuiteSparse only): AUTO takes the
    fewest predicted flops of AMD, METIS and CHOLMOD's nested dissection; AMD is Ceres' own;
    NESTED_DISSECTION the better of METIS and CHOLMOD's."""

    AUTO = 0
    AMD = 1
    NESTED_DISSECTION = 2


class GraphFormat(enum.IntEnum):
    """AUTO tells g2o from TORO by the tags, and TORO information from GTSAM's covariance
    EDGE2 entries by their content; GTSAM_GRAPH reads EDGE2 entries as covariance."""

    AUTO = 0
    G2O = 1
    TORO = 2
    GTSAM_GRAPH = 3


class InitMode(enum.IntEnum):
    """FILE: VERTEX poses (odometry when the file has none); ODOMETRY: chain consecutive
    ids; SPANNING_TREE: breadth-first tree over all edges (fewest hops from the first id)."""

    FILE = 0
    ODOMETRY = 1
    SPANNING_TREE = 2


@dataclass(frozen=True)
class OutlierOptions:
    """The explicit outlier mechanism for loop closures (see ``pose_graph.h``).

    A first solve with dynamic covariance scaling (Phi = ``dcs_phi``) on every loop closure;
    loop closures whose ``r^T Omega r`` then exceeds ``reject_chi2`` (0: the chi-square
    0.9999 quantile of the dimension) are switched off, and the rest is solved again plainly.
    """

    enabled: bool = False
    dcs_phi: float = 1.0
    reject_chi2: float = 0.0


@dataclass(frozen=True)
class PoseGraphOptions:
    """Mirrors ``cslam::PoseGraphOptions`` field by field."""

    max_iterations: int = 100  # LM iterations per solve
    function_tolerance: float = 1e-6  # stop when the relative cost decrease is below this
    gradient_tolerance: float = 1e-10  # stop when max |gradient| is below this
    parameter_tolerance: float = 1e-10  # stop when |step| / |x| is below this
    initial_trust_region_radius: float = 1e12  # 1 / initial LM damping (start near GN)
    max_solve_seconds: float = 1e6  # wall-clock bound of one solve
    linear_solver: LinearSolver = LinearSolver.SPARSE_NORMAL_CHOLESKY
    sparse_library: SparseLibrary = SparseLibrary.SUITE_SPARSE
    ordering: Ordering = Ordering.AUTO  # fill-reducing ordering of the sparse Cholesky
    num_threads: int = 1  # Jacobian evaluation and CHOLMOD threads
    outliers: OutlierOptions = field(default_factory=OutlierOptions)

    def to_core(self) -> _core.PoseGraphOptions:
        o = _core.PoseGraphOptions()
        o.max_iterations = self.max_iterations
        o.function_tolerance = self.function_tolerance
        o.gradient_tolerance = self.gradient_tolerance
        o.parameter_tolerance = self.parameter_tolerance
        o.initial_trust_region_radius = self.initial_trust_region_radius
        o.max_solve_seconds = self.max_solve_seconds
        o.linear_solver = int(self.linear_solver)
        o.sparse_library = int(self.sparse_library)
        o.ordering = int(self.ordering)
        o.num_threads = self.num_threads
        out = _core.OutlierOptions()
        out.enabled = self.outliers.enabled
        out.dcs_phi = self.outliers.dcs_phi
        out.reject_chi2 = self.outliers.reject_chi2
        o.outliers = out
        o.validate()
        return o


@dataclass(frozen=True)
class SolveProfile:
    """Where one solve's wall time went (see ``cslam::SolveProfile``), seconds."""

    build_seconds: float  # building the Ceres problem
    preprocess_seconds: float  # Ceres' preprocessor, block ordering included
    minimizer_seconds: float  # the LM loop (holds the evaluations and linear solves)
    residual_seconds: float  # cost-only evaluations
    jacobian_seconds: float  # residual + Jacobian evaluations
    linear_solver_seconds: float  # J^T J, factorization and solve, all iterations
    first_linear_solve_seconds: float  # the first one, with the symbolic analysis
    postprocess_seconds: float
    ordering_seconds: float  # our node ordering (part of build_seconds)
    ordering: str  # ceres-amd | amd | metis | nesdis
    ordering_candidates: str  # orderings tried with their node-level flops
    factor_nonzeros: float  # predicted nnz(L), 0 when Ceres ordered
    factor_flops: float  # predicted flops of one factorization, likewise
    linear_solves: int
    residual_evaluations: int
    jacobian_evaluations: int

    @staticmethod
    def from_core(p: _core.SolveProfile) -> SolveProfile:
        return SolveProfile(
            build_seconds=p.build_seconds,
            preprocess_seconds=p.preprocess_seconds,
            minimizer_seconds=p.minimizer_seconds,
            residual_seconds=p.residual_seconds,
            jacobian_seconds=p.jacobian_seconds,
            linear_solver_seconds=p.linear_solver_seconds,
            first_linear_solve_seconds=p.first_linear_solve_seconds,
            postprocess_seconds=p.postprocess_seconds,
            ordering_seconds=p.ordering_seconds,
            ordering=p.ordering,
            ordering_candidates=p.ordering_candidates,
            factor_nonzeros=p.factor_nonzeros,
            factor_flops=p.factor_flops,
            linear_solves=p.linear_solves,
            residual_evaluations=p.residual_evaluations,
            jacobian_evaluations=p.jacobian_evaluations,
        )


@dataclass(frozen=True)
class PoseGraphSummary:
    initial_error: float  # GTSAM graph error of the active edges, before
    final_error: float  # ... and after (no kernel applied)
    initial_cost: float  # optimized objective 0.5 sum rho(chi2), before
    final_cost: float  # ... and after
    iterations: int  # LM iterations, all stages
    successful_iterations: int
    stages: int  # 2 when the outlier mechanism re-solved
    termination: str  # converged | max_iterations | failure | nothing_to_solve
    message: str
    solve_seconds: float  # wall time, problem construction included
    rejected_edges: tuple[int, ...]  # edges switched off by the outlier mechanism
    profile: SolveProfile  # where the time went

    @staticmethod
    def from_core(s: _core.PoseGraphSummary) -> PoseGraphSummary:
        return PoseGraphSummary(
            initial_error=s.initial_error,
            final_error=s.final_error,
            initial_cost=s.initial_cost,
            final_cost=s.final_cost,
            iterations=s.iterations,
            successful_iterations=s.successful_iterations,
            stages=s.stages,
            termination=s.termination,
            message=s.message,
            solve_seconds=s.solve_seconds,
            rejected_edges=tuple(int(k) for k in s.rejected_edges),
            profile=SolveProfile.from_core(s.profile),
        )


@dataclass(frozen=True)
class EdgeArrays:
    from_ids: IntArray  # (M,)
    to_ids: IntArray  # (M,)
    measurements: FloatArray  # (M, 3) or (M, 7)
    information: FloatArray  # (M, D, D)
    is_loop_closure: npt.NDArray[np.bool_]  # (M,)
    active: npt.NDArray[np.bool_]  # (M,)


def _dims(dimension: int) -> tuple[int, int]:
    if dimension == 2:
        return 3, 3
    if dimension == 3:
        return 7, 6
    raise ValueError(f"dimension must be 2 or 3, got {dimension}")


class PoseGraph:
    """An SE(2) (``dimension=2``) or SE(3) (``dimension=3``) pose graph."""

    def __init__(self, dimension: int = 2) -> None:
        self._pose_size, self._dof = _dims(dimension)
        self._dimension = dimension
        self._g: _core.PoseGraph2 | _core.PoseGraph3 = (
            _core.PoseGraph2() if dimension == 2 else _core.PoseGraph3()
        )

    @classmethod
    def _wrap(cls, core: _core.PoseGraph2 | _core.PoseGraph3) -> PoseGraph:
        g = cls.__new__(cls)
        g._dimension = 2 if isinstance(core, _core.PoseGraph2) else 3
        g._pose_size, g._dof = _dims(g._dimension)
        g._g = core
        return g

    @property
    def dimension(self) -> int:
        return self._dimension

    @property
    def dof(self) -> int:
        """Tangent dimension: 3 (SE(2)) or 6 (SE(3))."""
        return self._dof

    @property
    def num_nodes(self) -> int:
        return int(self._g.num_nodes())

    @property
    def num_edges(self) -> int:
        return int(self._g.num_edges())

    def _rows(self, value: npt.ArrayLike, name: str) -> FloatArray:
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim == 1:
            arr = arr.reshape(1, -1)
        if arr.ndim != 2 or arr.shape[1] != self._pose_size:
            raise ValueError(f"{name} must have shape (N, {self._pose_size}), got {arr.shape}")
        return np.ascontiguousarray(arr)

    def add_nodes(self, ids: npt.ArrayLike, poses: npt.ArrayLike) -> None:
        id_arr = np.ascontiguousarray(np.asarray(ids, dtype=np.int64).reshape(-1))
        self._g.add_nodes(id_arr, self._rows(poses, "poses"))

    def add_node(self, node_id: int, pose: npt.ArrayLike) -> None:
        self.add_nodes([node_id], pose)

    def add_edges(
        self,
        from_ids: npt.ArrayLike,
        to_ids: npt.ArrayLike,
        measurements: npt.ArrayLike,
        information: npt.ArrayLike,
        kernel: RobustKernel = RobustKernel.NONE,
        width: float = 1.0,
        kind: EdgeKind = EdgeKind.AUTO,
    ) -> None:
        """Adds M edges; ``information`` is (M, D, D) or one (D, D) for all."""
        f = np.ascontiguousarray(np.asarray(from_ids, dtype=np.int64).reshape(-1))
        t = np.ascontiguousarray(np.asarray(to_ids, dtype=np.int64).reshape(-1))
        z = self._rows(measurements, "measurements")
        info = np.asarray(information, dtype=np.float64)
        d = self._dof
        if info.shape == (d, d):
            info = np.broadcast_to(info, (f.size, d, d))
        if info.shape != (f.size, d, d):
            raise ValueError(f"information must have shape ({f.size}, {d}, {d}), got {info.shape}")
        flat = np.ascontiguousarray(info.reshape(f.size, d * d))
        self._g.add_edges(f, t, z, flat, int(kernel), float(width), int(kind))

    def add_edge(
        self,
        from_id: int,
        to_id: int,
        measurement: npt.ArrayLike,
        information: npt.ArrayLike,
        kernel: RobustKernel = RobustKernel.NONE,
        width: float = 1.0,
        kind: EdgeKind = EdgeKind.AUTO,
    ) -> int:
        """Adds one edge and returns its index."""
        self.add_edges(
            [from_id], [to_id], measurement, np.asarray(information)[None], kernel, width, kind
        )
        return self.num_edges - 1

    def node_ids(self) -> IntArray:
        return np.asarray(self._g.node_ids(), dtype=np.int64)

    def poses(self) -> FloatArray:
        """(N, 3) or (N, 7), rows in :meth:`node_ids` order."""
        return np.asarray(self._g.poses(), dtype=np.float64)

    def set_poses(self, poses: npt.ArrayLike) -> None:
        self._g.set_poses(self._rows(poses, "poses"))

    def set_fixed(self, node_id: int, fixed: bool = True) -> None:
        """Fixed nodes are the gauge; with none fixed the first node added is."""
        self._g.set_fixed(int(node_id), bool(fixed))

    def is_fixed(self, node_id: int) -> bool:
        return bool(self._g.is_fixed(int(node_id)))

    def edges(self) -> EdgeArrays:
        f, t, z, info, kind, active = self._g.edge_arrays()
        d = self._dof
        return EdgeArrays(
            from_ids=np.asarray(f, dtype=np.int64),
            to_ids=np.asarray(t, dtype=np.int64),
            measurements=np.asarray(z, dtype=np.float64),
            information=np.asarray(info, dtype=np.float64).reshape(-1, d, d),
            is_loop_closure=np.asarray(kind) == int(EdgeKind.LOOP_CLOSURE),
            active=np.asarray(active) != 0,
        )

    def set_edge_losses(self, indices: npt.ArrayLike, kernel: RobustKernel, width: float) -> None:
        """Sets the robust kernel of the listed edges."""
        idx = [int(i) for i in np.asarray(indices, dtype=np.int64).reshape(-1)]
        self._g.set_edge_losses(idx, int(kernel), float(width))

    def set_edge_active(self, index: int, active: bool) -> None:
        self._g.set_edge_active(int(index), bool(active))

    def error(self) -> float:
        """GTSAM's graph error ``0.5 sum r^T Omega r`` over the active edges."""
        return float(self._g.error())

    def edge_chi2(self) -> FloatArray:
        """``r^T Omega r`` per edge, inactive edges included."""
        return np.asarray(self._g.edge_chi2(), dtype=np.float64)

    def optimize(self, options: PoseGraphOptions | None = None) -> PoseGraphSummary:
        """Levenberg-Marquardt from the current poses (GIL released)."""
        opts = (options or PoseGraphOptions()).to_core()
        return PoseGraphSummary.from_core(self._g.optimize(opts))

    def optimize_subset(
        self, ids: npt.ArrayLike, options: PoseGraphOptions | None = None
    ) -> PoseGraphSummary:
        """Optimizes only ``ids``; their other neighbours stay where they are."""
        opts = (options or PoseGraphOptions()).to_core()
        id_list = [int(i) for i in np.asarray(ids, dtype=np.int64).reshape(-1)]
        return PoseGraphSummary.from_core(self._g.optimize_subset(id_list, opts))

    def marginal_covariances(self, ids: npt.ArrayLike) -> FloatArray:
        """(K, D, D) marginal covariances in the right-perturbation tangent space."""
        id_list = [int(i) for i in np.asarray(ids, dtype=np.int64).reshape(-1)]
        cov = np.asarray(self._g.marginal_covariances(id_list), dtype=np.float64)
        return cov.reshape(-1, self._dof, self._dof)

    def to_g2o(self, include_inactive: bool = False) -> str:
        return str(self._g.format_g2o(include_inactive))

    def to_toro(self, include_inactive: bool = False) -> str:
        if not isinstance(self._g, _core.PoseGraph2):
            raise ValueError("TORO files hold SE(2) graphs only")
        return str(_core.format_toro(self._g, include_inactive))

    def write(self, path: str | Path, fmt: str = "g2o", include_inactive: bool = False) -> None:
        """Writes the graph with its current poses as ``g2o`` or ``toro``."""
        if fmt == "g2o":
            text = self.to_g2o(include_inactive)
        elif fmt == "toro":
            text = self.to_toro(include_inactive)
        else:
            raise ValueError(f"fmt must be 'g2o' or 'toro', got {fmt!r}")
        _core.write_text_file(str(path), text)


@dataclass(frozen=True)
class LoadedGraph:
    graph: PoseGraph
    lines: int  # lines read
    num_vertices: int  # VERTEX lines
    skipped_tags: dict[str, int]  # non-pose-graph tags skipped, with their line counts
    fixed_ids: tuple[int, ...]  # from FIX lines
    repaired_edges: int  # information matrices replaced (repair_information=True)
    format: GraphFormat  # the dialect read (AUTO only for a file without graph lines)
    format_note: str  # TORO files: how EDGE2 entries were read and why ('' otherwise)


def _load(file: _core.GraphFile, init: InitMode, repair: bool) -> LoadedGraph:
    core, repaired = (
        _core.build_pose_graph2(file, int(init), repair)
        if file.dimension == 2
        else _core.build_pose_graph3(file, int(init), repair)
    )
    return LoadedGraph(
        graph=PoseGraph._wrap(core),
        repaired_edges=int(repaired),
        lines=int(file.lines),
        num_vertices=int(file.num_vertices),
        skipped_tags={str(k): int(v) for k, v in file.skipped_tags.items()},
        fixed_ids=tuple(int(i) for i in file.fixed_ids),
        format=GraphFormat(int(file.format)),
        format_note=str(file.format_note),
    )


def read_pose_graph(
    path: str | Path,
    fmt: GraphFormat = GraphFormat.AUTO,
    init: InitMode = InitMode.FILE,
    repair_information: bool = False,
) -> LoadedGraph:
    """Reads a g2o/TORO file (parsed in C++). Raises GraphParseError naming the line.

    An information matrix that is not positive definite is an error unless
    ``repair_information``: then it is replaced by the nearest positive-definite one
    (eigenvalues clamped to 1e-9 of the largest) and counted in ``repaired_edges``.
    """
    return _load(_core.read_graph_file(str(path), int(fmt)), init, repair_information)


def parse_pose_graph(
    text: str,
    fmt: GraphFormat = GraphFormat.AUTO,
    init: InitMode = InitMode.FILE,
    repair_information: bool = False,
) -> LoadedGraph:
    """Parses g2o/TORO text, as :func:`read_pose_graph`."""
    return _load(_core.parse_graph(text, int(fmt)), init, repair_information)


@dataclass(frozen=True)
class SessionSummary:
    """One file of a merge (see ``cpp/include/cslam/pose_graph_merge.h``)."""

    name: str  # the path as given
    key_prefix: str  # GTSAM Symbol letter shared by all its vertices ('' when none)
    vertices: int  # VERTEX lines
    duplicate_vertices: int  # also written, at the same pose, by an earlier file
    edges: int  # EDGE lines
    inter_session_edges: int  # edges with an end among another file's vertices
    duplicate_edges: int  # dropped: an earlier file has the same edge


@dataclass(frozen=True)
class MergedGraph:
    """Several files read as sessions of one graph, duplicates dropped."""

    loaded: LoadedGraph  # the merged graph, as one file's read gives it
    sessions: tuple[SessionSummary, ...]  # per file, in the order given
    duplicate_edges: int  # dropped over all files
    conflicting_edges: int  # same pair measured differently in two files: both kept
    inter_session_edges: int  # merged edges between two sessions' vertices
    components: int  # connected components (sessions no closure links stay apart)
    anchors: tuple[int, ...]  # nodes fixed by the merge: each FIX-less component's lowest id


def node_label(node_id: int) -> str:
    """``'a12'`` for a GTSAM Symbol key (letter in the top byte), else the decimal id."""
    return str(_core.node_label(int(node_id)))


def read_pose_graph_sessions(
    paths: list[str | Path],
    fmt: GraphFormat = GraphFormat.AUTO,
    init: InitMode = InitMode.FILE,
    repair_information: bool = False,
) -> MergedGraph:
    """Reads each file (a robot's or a day's graph) and merges them into one graph.

    Node ids must be unique across files (GTSAM Symbol keys are); an edge that an earlier
    file already has (an inter-robot closure written in both robots' files, in either
    direction) is dropped, a vertex written twice must carry the same pose. Raises
    ValueError naming the file and line of the first problem.
    """
    names = [str(p) for p in paths]
    files = []
    for name in names:
        try:
            files.append(_core.read_graph_file(name, int(fmt)))
        except ValueError as exc:  # GraphParseError: "line N: ..."
            raise ValueError(f"{name}: {exc}") from None
    merged, report = _core.merge_graph_files(files, names, int(init), repair_information)
    return MergedGraph(
        loaded=_load(merged, init, repair_information),
        sessions=tuple(
            SessionSummary(
                name=str(r.name),
                key_prefix=str(r.key_prefix),
                vertices=int(r.vertices),
                duplicate_vertices=int(r.duplicate_vertices),
                edges=int(r.edges),
                inter_session_edges=int(r.inter_session_edges),
                duplicate_edges=int(r.duplicate_edges),
            )
            for r in report.sessions
        ),
        duplicate_edges=int(report.duplicate_edges),
        conflicting_edges=int(report.conflicting_edges),
        inter_session_edges=int(report.inter_session_edges),
        components=int(report.components),
        anchors=tuple(int(a) for a in report.anchors),
    )


@dataclass(frozen=True)
class IncrementalOptions:
    """Mirrors ``cslam::IncrementalOptions``."""

    window_nodes: int = 25  # most recent nodes optimized at every update
    local_max_iterations: int = 4  # LM iterations of the local solve
    global_every: int = 250  # updates between global solves (0: only in finish())
    global_max_iterations: int = 10  # LM iterations of a periodic global solve
    global_max_seconds: float = 0.25  # wall-clock bound of a periodic global solve
    solver: PoseGraphOptions = field(default_factory=PoseGraphOptions)

    def to_core(self) -> _core.IncrementalOptions:
        o = _core.IncrementalOptions()
        o.window_nodes = self.window_nodes
        o.local_max_iterations = self.local_max_iterations
        o.global_every = self.global_every
        o.global_max_iterations = self.global_max_iterations
        o.global_max_seconds = self.global_max_seconds
        o.solver = self.solver.to_core()
        o.validate()
        return o


@dataclass(frozen=True)
class IncrementalUpdate:
    global_solve: bool  # this update ran the periodic global solve
    optimized_nodes: int  # nodes free in this update's solve
    summary: PoseGraphSummary


class IncrementalPoseGraph:
    """Online pose graph: add a node and its edges, then :meth:`update` (bounded time)."""

    def __init__(self, dimension: int = 2, options: IncrementalOptions | None = None) -> None:
        self._pose_size, self._dof = _dims(dimension)
        core_opts = (options or IncrementalOptions()).to_core()
        self._inc: _core.IncrementalPoseGraph2 | _core.IncrementalPoseGraph3 = (
            _core.IncrementalPoseGraph2(core_opts)
            if dimension == 2
            else _core.IncrementalPoseGraph3(core_opts)
        )

    def add_node(self, node_id: int, pose: npt.ArrayLike) -> None:
        row = np.ascontiguousarray(np.asarray(pose, dtype=np.float64).reshape(1, -1))
        if row.shape[1] != self._pose_size:
            raise ValueError(f"pose must have {self._pose_size} entries, got {row.shape[1]}")
        self._inc.add_node(int(node_id), row)

    def add_edge(
        self,
        from_id: int,
        to_id: int,
        measurement: npt.ArrayLike,
        information: npt.ArrayLike,
        kernel: RobustKernel = RobustKernel.NONE,
        width: float = 1.0,
        kind: EdgeKind = EdgeKind.AUTO,
    ) -> int:
        row = np.ascontiguousarray(np.asarray(measurement, dtype=np.float64).reshape(1, -1))
        if row.shape[1] != self._pose_size:
            raise ValueError(f"measurement must have {self._pose_size} entries")
        info = np.ascontiguousarray(np.asarray(information, dtype=np.float64))
        if info.shape != (self._dof, self._dof):
            raise ValueError(f"information must be ({self._dof}, {self._dof}), got {info.shape}")
        return int(
            self._inc.add_edge(
                int(from_id), int(to_id), row, info, int(kernel), float(width), int(kind)
            )
        )

    def update(self) -> IncrementalUpdate:
        """Re-optimizes after the nodes and edges added since the last update."""
        r = self._inc.update()
        return IncrementalUpdate(
            global_solve=bool(r.global_solve),
            optimized_nodes=int(r.optimized_nodes),
            summary=PoseGraphSummary.from_core(r.summary),
        )

    def finish(self) -> PoseGraphSummary:
        """Global solve to convergence (warm-started batch optimum)."""
        return PoseGraphSummary.from_core(self._inc.finish())

    @property
    def graph(self) -> PoseGraph:
        """A view of the graph (valid while this object lives)."""
        return PoseGraph._wrap(self._inc.graph())
