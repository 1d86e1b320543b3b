"""The pairwise consistency filter from Python: decisions, inter-chain closures, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from cslam_hil.core.loop_consistency import ConsistencyOptions, LoopConsistencyFilter
from cslam_hil.core.se2 import between, compose

_ODO_INFO = np.diag([1e4, 1e4, 1e5])
_LOOP_INFO = np.diag([2500.0, 2500.0, 4e4])


def _square(n: int = 60) -> np.ndarray:
    """A 10 m square driven twice, a node every 1 m."""
    pts = []
    for lap in range(2):
        for side in range(4):
            for s in range(10):
                if len(pts) < n:
                    x, y = [(s, 0), (10, s), (10 - s, 10), (0, 10 - s)][side]
                    pts.append((x, y, side * np.pi / 2))
        del lap
    return np.array(pts, dtype=float)


def _filter(truth: np.ndarray, chain_origin: np.ndarray | None = None) -> LoopConsistencyFilter:
    f = LoopConsistencyFilter()
    c = f.add_chain(truth[0] if chain_origin is None else chain_origin)
    for j in range(1, len(truth)):
        f.add_odometry(c, between(truth[j - 1], truth[j]), _ODO_INFO)
    return f


def test_true_closures_agree_and_a_wrong_one_is_held_out() -> None:
    truth = _square()
    f = _filter(truth)
    assert f.chain_size(0) == len(truth)
    assert np.allclose(f.chain_pose(0, 45), truth[45])
    assert f.add_closure(0, 2, 0, 42, between(truth[2], truth[42]), _LOOP_INFO) == [0]
    wrong = compose(between(truth[5], truth[44]), np.array([2.0, -1.0, 0.7]))
    assert f.add_closure(0, 5, 0, 44, wrong, _LOOP_INFO) == []
    assert f.add_closure(0, 8, 0, 48, between(truth[8], truth[48]), _LOOP_INFO) == [2]
    assert f.accepted_closures() == [0, 2]
    assert f.pairs_tested == 3
    assert f.gate == pytest.approx(25.90, abs=0.01)  # chi-square(3) at 0.99999
    assert not f.last_budget_hit


def test_two_chains_in_unrelated_frames() -> None:
    truth = _square()
    a, b = truth[:30], truth[25:]
    f = LoopConsistencyFilter()
    ca = f.add_chain(a[0])
    cb = f.add_chain((100.0, -40.0, 2.0))  # b's own frame: nothing about a leaks
    for j in range(1, len(a)):
        f.add_odometry(ca, between(a[j - 1], a[j]), _ODO_INFO)
    for j in range(1, len(b)):
        f.add_odometry(cb, between(b[j - 1], b[j]), _ODO_INFO)
    # Node 25 + m of the truth is node m of b; b revisits a's start from its node 15 on.
    pairs = [(2, 17), (5, 20), (8, 23)]
    for n, (i, m) in enumerate(pairs):
        assert f.add_closure(ca, i, cb, m, between(a[i], b[m]), _LOOP_INFO) == [n]
    # Given from b to a, a closure is turned round and tested the same way.
    assert f.add_closure(cb, 19, ca, 4, between(b[19], a[4]), _LOOP_INFO) == [3]
    off = compose(between(a[6], b[21]), np.array([1.5, 0.0, 0.0]))
    assert f.add_closure(ca, 6, cb, 21, off, _LOOP_INFO) == []


def test_bad_input_is_refused_with_a_reason() -> None:
    f = _filter(_square(10))
    with pytest.raises(IndexError):
        f.add_closure(0, 2, 0, 40, np.zeros(3), _LOOP_INFO)
    with pytest.raises(ValueError, match="3x3"):
        f.add_odometry(0, np.zeros(3), np.eye(2))
    with pytest.raises(ValueError, match="positive semi-definite"):
        f.add_odometry(0, np.zeros(3), -np.eye(3))
    assert f.chain_size(0) == 10
    with pytest.raises(ValueError, match="probability"):
        ConsistencyOptions(probability=1.0).validate()
    with pytest.raises(ValueError, match="max_nodes"):
        ConsistencyOptions(max_nodes=0).validate()
