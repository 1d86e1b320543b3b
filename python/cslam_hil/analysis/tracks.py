"""What the analysis works on: tracks with covariance, GPS fixes, features, fusion events.

Everything is in the local ENU frame (metres) of the log's geodetic origin; times are UTC
nanoseconds (MCAP ``log_time``). A :class:`Track` is one estimator's output for one boat
(``label`` "clsf" for the fused estimate, "single" for the same boat's plain EKF-SLAM);
:class:`LogData` gathers what one or more logs hold.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["FeatureMap", "FixSeries", "LogData", "Track", "TruthData", "cov_norm_m2"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def cov_norm_m2(P_xy: FloatArray) -> FloatArray:
    """Spectral norm (largest eigenvalue) of each 2x2 position covariance, m^2.

    For a symmetric PSD 2x2 [[a, b], [b, c]]: (a + c)/2 + sqrt(((a - c)/2)^2 + b^2).
    """
    a = P_xy[..., 0, 0]
    b = P_xy[..., 0, 1]
    c = P_xy[..., 1, 1]
    out: FloatArray = 0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b)
    return out


@dataclass
class Track:
    """A pose estimate over time with its 2x2 position covariance."""

    vehicle: str
    label: str
    t_ns: IntArray
    xy_m: FloatArray  # (N, 2)
    yaw_rad: FloatArray  # (N,)
    P_xy_m2: FloatArray  # (N, 2, 2)
    P_yaw_rad2: FloatArray | None = None  # (N,) when known

    def __post_init__(self) -> None:
        n = self.t_ns.shape[0]
        if (
            self.xy_m.shape != (n, 2)
            or self.yaw_rad.shape != (n,)
            or self.P_xy_m2.shape
            != (
                n,
                2,
                2,
            )
        ):
            raise ValueError(f"inconsistent track arrays for {self.vehicle}/{self.label}")
        if n > 1 and np.any(np.diff(self.t_ns) < 0):
            order = np.argsort(self.t_ns, kind="stable")
            self.t_ns = self.t_ns[order]
            self.xy_m = self.xy_m[order]
            self.yaw_rad = self.yaw_rad[order]
            self.P_xy_m2 = self.P_xy_m2[order]
            if self.P_yaw_rad2 is not None:
                self.P_yaw_rad2 = self.P_yaw_rad2[order]

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def window(self, start_ns: int | None, end_ns: int | None = None) -> Track:
        keep = np.ones(len(self), dtype=bool)
        if start_ns is not None:
            keep &= self.t_ns >= start_ns
        if end_ns is not None:
            keep &= self.t_ns <= end_ns
        return Track(
            self.vehicle,
            self.label,
            self.t_ns[keep],
            self.xy_m[keep],
            self.yaw_rad[keep],
            self.P_xy_m2[keep],
            None if self.P_yaw_rad2 is None else self.P_yaw_rad2[keep],
        )


@dataclass
class FixSeries:
    """GNSS fixes in ENU with their 1-sigma horizontal accuracy."""

    vehicle: str
    t_ns: IntArray
    xy_m: FloatArray
    sigma_m: FloatArray


@dataclass
class FeatureMap:
    """Feature estimates at one time (the latest global map, or a boat's sub-map)."""

    t_ns: int
    xy_m: FloatArray  # (K, 2)
    P_xy_m2: FloatArray  # (K, 2, 2)
    label: str = "global"


@dataclass
class TruthData:
    """Ground truth: per-boat trajectories (interpolated on demand) and true features."""

    trajectories: dict[str, tuple[IntArray, FloatArray, FloatArray]]  # t_ns, xy (N,2), yaw
    features_xy_m: FloatArray  # (K, 2)
    feature_names: list[str]
    source: str  # "simulation", "gps", "file"
    # Interpolate only between reference samples at most this far apart: a GNSS outage leaves
    # a gap across which a straight line is no reference for a turning boat.
    max_gap_ns: int | None = None

    def position_at(self, vehicle: str, t_ns: IntArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Truth positions at ``t_ns`` by linear interpolation; mask of times covered by it."""
        tt, xy, _ = self.trajectories[vehicle]
        inside = (t_ns >= tt[0]) & (t_ns <= tt[-1])
        if self.max_gap_ns is not None and len(tt) >= 2:
            j = np.clip(np.searchsorted(tt, t_ns, side="right"), 1, len(tt) - 1)
            inside &= (tt[j] - tt[j - 1]) <= self.max_gap_ns
        tf = tt.astype(np.float64)
        q = t_ns.astype(np.float64)
        out = np.stack([np.interp(q, tf, xy[:, 0]), np.interp(q, tf, xy[:, 1])], axis=1)
        return out, inside


@dataclass
class LogData:
    """What one or more logs hold, gathered per boat."""

    tracks: dict[tuple[str, str], Track] = field(default_factory=dict)  # (vehicle, label)
    gps: dict[str, FixSeries] = field(default_factory=dict)
    feature_maps: list[FeatureMap] = field(default_factory=list)
    fusion_times_ns: list[int] = field(default_factory=list)
    origin_lat_lon_deg: tuple[float, float] | None = None
    metadata: dict[str, str] = field(default_factory=dict)
    truncated_files: list[str] = field(default_factory=list)
    messages_read: int = 0
    # From each boat's /health: (log time, vehicle, estimate inconsistent, reason).
    consistency: list[tuple[int, str, bool, str]] = field(default_factory=list)

    def vehicles(self) -> list[str]:
        return sorted({v for v, _ in self.tracks} | set(self.gps))

    def labels(self, vehicle: str) -> list[str]:
        return sorted(lbl for v, lbl in self.tracks if v == vehicle)
