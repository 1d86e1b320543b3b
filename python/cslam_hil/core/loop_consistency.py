"""Pairwise consistency of loop closures, from the C++ core (``cslam/loop_consistency.h``).

Each trajectory (session) is an odometry chain; a loop closure links a node of one chain to a
node of the same or another chain. Two closures between the same chains agree when the
transform they imply between the chains' dead-reckoning frames (the identity within one
chain) is the same within a chi-square(3) gate on the covariance of both closures and of
the odometry edges between their endpoints. :class:`LoopConsistencyFilter` keeps, online,
the largest set of mutually consistent closures (the idea of PCM, Mangelson et al. 2018);
``docs/graph-slam.md`` derives the test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cslam_hil import _core

__all__ = ["ConsistencyOptions", "LoopConsistencyFilter"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ConsistencyOptions:
    """The gates and the search budget of :class:`LoopConsistencyFilter`."""

    # Two closures agree below the chi-square(3) quantile of this probability.
    probability: float = 0.99999
    # A closure within one chain is refused alone when it fails the chain's dead reckoning
    # at this chi-square(3) probability; 0: no such test.
    chain_probability: float = 0.0
    # Branch-and-bound nodes per update of the largest consistent set (greedy beyond).
    max_nodes: int = 20000

    def to_core(self) -> _core.PairwiseFilterOptions:
        o = _core.PairwiseFilterOptions()
        o.probability = self.probability
        o.chain_probability = self.chain_probability
        o.max_nodes = self.max_nodes
        o.validate()
        return o

    def validate(self) -> None:
        self.to_core()


def _covariance(information: npt.ArrayLike) -> FloatArray:
    info = np.asarray(information, dtype=np.float64)
    if info.shape != (3, 3) or not np.all(np.isfinite(info)):
        raise ValueError(f"information must be a finite 3x3 matrix, got shape {info.shape}")
    cov = np.linalg.inv(info)
    return 0.5 * (cov + cov.T)


class LoopConsistencyFilter:
    """Odometry chains and the closures between their nodes, filtered online.

    Chains are numbered from 0 in the order :meth:`add_chain` creates them; node 0 of a
    chain is its origin, node ``n`` follows the ``n``-th odometry increment. Closures are
    numbered in the order they are added.
    """

    def __init__(self, options: ConsistencyOptions | None = None) -> None:
        self.options = options or ConsistencyOptions()
        self._f = _core.PairwiseConsistencyFilter(self.options.to_core())

    def add_chain(self, origin: npt.ArrayLike = (0.0, 0.0, 0.0)) -> int:
        return int(self._f.add_chain(np.asarray(origin, dtype=np.float64)))

    def add_odometry(
        self, chain: int, increment: npt.ArrayLike, information: npt.ArrayLike
    ) -> None:
        """Appends a node: the increment (pose of the new node in the last one's frame) and
        the information matrix of its right perturbation, as a pose-graph edge holds it."""
        self._f.add_odometry(
            chain, np.asarray(increment, dtype=np.float64), _covariance(information)
        )

    def add_closure(
        self,
        from_chain: int,
        from_node: int,
        to_chain: int,
        to_node: int,
        measurement: npt.ArrayLike,
        information: npt.ArrayLike,
    ) -> list[int]:
        """Adds a closure (``to_node``'s pose in ``from_node``'s frame); returns the closures
        whose acceptance changed, this one included when it is accepted."""
        return list(
            self._f.add_closure(
                from_chain,
                from_node,
                to_chain,
                to_node,
                np.asarray(measurement, dtype=np.float64),
                _covariance(information),
            )
        )

    def accepted(self, closure: int) -> bool:
        return bool(self._f.accepted(closure))

    def chain_size(self, chain: int) -> int:
        return int(self._f.chain_size(chain))

    def chain_pose(self, chain: int, node: int) -> FloatArray:
        """A node's dead-reckoning pose in its chain's frame."""
        return np.asarray(self._f.chain_pose(chain, node), dtype=np.float64)

    def drift_covariance(self, chain: int, a: int, b: int, frame: int | None = None) -> FloatArray:
        """Covariance of the drift the odometry edges between nodes a and b accumulate, as a
        perturbation in the frame of node ``frame`` (None: the chain's frame)."""
        w = np.asarray(self._f.drift_covariance(chain, a, b), dtype=np.float64)
        if frame is None:
            return w
        x, y, th = self.chain_pose(chain, frame)
        c, s = np.cos(th), np.sin(th)
        # Ad(T)^-1 = Ad(T^-1): rotate by -th, with the lever arm of T^-1's translation.
        xi, yi = -(c * x + s * y), -(-s * x + c * y)
        ad_inv = np.array([[c, s, yi], [-s, c, -xi], [0.0, 0.0, 1.0]])
        out = ad_inv @ w @ ad_inv.T
        return np.asarray(0.5 * (out + out.T), dtype=np.float64)

    @property
    def num_closures(self) -> int:
        return int(self._f.num_closures)

    @property
    def gate(self) -> float:
        """The pairwise chi-square(3) gate."""
        return float(self._f.gate)

    @property
    def pairs_tested(self) -> int:
        return int(self._f.pairs_tested)

    @property
    def last_budget_hit(self) -> bool:
        """The last update's search ran out of nodes and finished greedily."""
        return bool(self._f.last_budget_hit)

    def accepted_closures(self) -> list[int]:
        return [c for c in range(self.num_closures) if self.accepted(c)]
