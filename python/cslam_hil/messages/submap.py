"""A closed sub-map: what a vehicle hands to the fusion node (CLSF)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["ClosedSubmap"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ClosedSubmap:
    """A vehicle's closed local sub-map (CLSF): its EKF-SLAM state in the sub-map frame with
    the full covariance, and the sub-map origin in the local tangent plane (ENU) with its
    covariance. What a boat sends the fusion node (link/codec.py) and records on
    ``/submap/closed``. Times on the boat's host monotonic scale, ns."""

    vehicle_id: int
    sequence: int
    opened_ns: int
    closed_ns: int
    origin: tuple[float, float, float]
    origin_covariance: tuple[float, ...]  # 3x3 row-major
    state: tuple[float, ...]
    covariance: tuple[float, ...]  # n x n row-major
    feature_ids: tuple[int, ...]
    reason: str
    feature_confirmed: tuple[bool, ...] = ()  # per feature: promoted (not tentative)
    vehicle_state_dim: int = 3  # state entries before the first feature

    @property
    def state_array(self) -> FloatArray:
        return np.asarray(self.state, dtype=np.float64)

    @property
    def covariance_array(self) -> FloatArray:
        n = len(self.state)
        return np.asarray(self.covariance, dtype=np.float64).reshape(n, n)

    def as_dict(self) -> dict[str, Any]:
        return {
            "vehicle_id": self.vehicle_id,
            "sequence": self.sequence,
            "opened_ns": self.opened_ns,
            "closed_ns": self.closed_ns,
            "origin": list(self.origin),
            "origin_covariance": list(self.origin_covariance),
            "state": list(self.state),
            "covariance": list(self.covariance),
            "feature_ids": list(self.feature_ids),
            "reason": self.reason,
            "feature_confirmed": list(self.feature_confirmed),
            "vehicle_state_dim": self.vehicle_state_dim,
        }
