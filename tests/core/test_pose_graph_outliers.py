"""False loop closures: 10 % random outliers added to intel and M3500.

Plain least squares is dragged far from the clean optimum; the outlier mechanism (DCS on
loop closures, switch-off of the inconsistent ones, plain re-solve) returns a trajectory
within 0.1 m RMS of the clean optimum, with the false closures switched off.
Plain LM is capped at 10 iterations: the random long-range edges fill in the Cholesky
factor (0.5 s per iteration on M3500) and it is already 40 m off by then.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pgo_gtsam import TIGHT, positions

from cslam_hil.core import OutlierOptions, PoseGraph, PoseGraphOptions, read_pose_graph

CASES = ["pose_graphs_2d/intel.g2o", "pose_graphs_2d/input_M3500_g2o.g2o"]


def _with_false_loop_closures(graph: PoseGraph, fraction: float, seed: int) -> list[int]:
    """Adds round(fraction * edges) loop closures between random non-adjacent node pairs,
    with random measurements and the median loop-closure information of the file."""
    rng = np.random.default_rng(seed)
    edges = graph.edges()
    info = np.median(edges.information[edges.is_loop_closure], axis=0)
    ids = graph.node_ids()
    count = round(fraction * graph.num_edges)
    added = []
    while len(added) < count:
        a, b = rng.choice(ids, size=2, replace=False)
        if abs(int(a) - int(b)) <= 1:
            continue
        z = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-np.pi, np.pi)])
        added.append(graph.add_edge(int(a), int(b), z, info))
    return added


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


@pytest.fixture(scope="module", params=CASES)
def case(request: pytest.FixtureRequest, shared_data: Path) -> tuple[str, np.ndarray]:
    clean = read_pose_graph(shared_data / request.param).graph
    clean.optimize(TIGHT)
    return request.param, positions(clean)


def test_plain_lm_is_ruined_and_the_outlier_mechanism_recovers(
    case: tuple[str, np.ndarray], shared_data: Path
) -> None:
    name, clean = case
    plain = read_pose_graph(shared_data / name).graph
    added = _with_false_loop_closures(plain, 0.10, seed=5)
    plain.optimize(PoseGraphOptions(max_iterations=10))
    assert _rms(positions(plain), clean) > 1.0

    robust = read_pose_graph(shared_data / name).graph
    assert _with_false_loop_closures(robust, 0.10, seed=5) == added
    summary = robust.optimize(PoseGraphOptions(outliers=OutlierOptions(enabled=True)))
    assert summary.termination == "converged", summary.message
    assert _rms(positions(robust), clean) < 0.1
    rejected = set(summary.rejected_edges)
    # Nearly every false closure is switched off, and few true ones.
    assert len(rejected & set(added)) >= 0.98 * len(added)
    assert len(rejected - set(added)) <= 0.02 * len(added)
