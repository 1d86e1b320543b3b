"""The typed CLSF wrapper: values through the bindings, misuse as ValueError."""

from __future__ import annotations

import numpy as np
import pytest

from cslam_hil.core import se2
from cslam_hil.core.clsf import (
    AlignmentOptions,
    Clsf,
    FusionOptions,
    FusionPolicy,
    LocalMap,
    align_constellations,
    transform_local_state,
)


def test_fusion_of_a_shared_feature_averages_it_and_shrinks_the_pose_covariance() -> None:
    clsf = Clsf()
    clsf.add_vehicle(1, [0.0, 0.0, 0.0], np.zeros((3, 3)))
    first = LocalMap.create(1, [0.0, 0.0, 0.0], [7], [[5.0, 0.0]], np.diag([0, 0, 0, 0.1, 0.1]))
    clsf.fuse([first])
    # Second sub-map (origin = the fused pose 0): the feature seen at 5.2 with variance 0.1
    # relative to a pose that itself has variance 0.3 in x.
    p = np.zeros((5, 5))
    p[0, 0] = 0.3
    p[3, 3] = 0.3 + 0.1
    p[0, 3] = p[3, 0] = 0.3
    p[4, 4] = 0.1
    second = LocalMap.create(1, [0.0, 0.0, 0.0], [7], [[5.2, 0.0]], p)
    s = clsf.fuse([second])
    assert s.duplicates_found == 1
    assert s.features_added == 0
    # x: global feature 5.0 (var 0.1); local: m - x_v = 5.2 - 0 measured with var 0.1, so the
    # pose x becomes 5.0 - 5.2 = -0.2 weighted: K = 0.3 / (0.1 + 0.4) on the residual -0.2.
    x = clsf.state
    assert x[0] == pytest.approx(0.0 - 0.3 / 0.5 * 0.2)
    assert clsf.covariance[0, 0] == pytest.approx(0.3 - 0.3 * 0.3 / 0.5)
    assert s.position_trace_after_m2[0] < s.position_trace_before_m2[0]
    assert list(clsf.feature_ids) == [7]


def test_transform_local_state_matches_se2() -> None:
    origin = np.array([1.0, -2.0, 0.7])
    local = np.array([3.0, 1.0, 0.2, 4.0, -1.0])
    out, j_o, j_l = transform_local_state(origin, local)
    assert np.allclose(out[:3], se2.compose(origin, local[:3]))
    assert np.allclose(out[3:], se2.transform_point(origin, local[3:]))
    assert j_o.shape == (5, 3)
    assert j_l.shape == (5, 5)


def test_misuse_raises_value_error() -> None:
    with pytest.raises(ValueError, match="covariance must be 5x5"):
        LocalMap.create(1, [0, 0, 0], [1], [[1.0, 2.0]], np.eye(3))
    with pytest.raises(ValueError, match="gate_chi2"):
        FusionOptions(gate_chi2=-1.0).validate()
    with pytest.raises(ValueError, match="every_distance_m"):
        FusionPolicy(every_distance_m=-1.0).validate()
    clsf = Clsf()
    with pytest.raises(ValueError, match="unknown vehicle id 3"):
        clsf.fuse([LocalMap.create(3, [0, 0, 0], [], np.zeros((0, 2)), np.zeros((3, 3)))])


def test_policy_and_alignment_through_the_wrapper() -> None:
    assert FusionPolicy(every_ns=10).due(10, 0, 0.0, 0)
    assert not FusionPolicy(every_features=5).due(0, 0, 0.0, 4)
    rng = np.random.default_rng(4)
    glob = rng.uniform(-50, 50, size=(12, 2))
    t = np.array([30.0, -70.0, 2.2])
    local = np.array([se2.inverse_transform_point(t, g) for g in glob[:6]])
    r = align_constellations(local, glob, AlignmentOptions())
    assert r.aligned
    assert np.allclose(r.T_global_local, t, atol=1e-9)
    assert r.inliers == 6
