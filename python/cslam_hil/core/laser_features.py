"""Laser point and corner features from the C++ core (``cpp/include/cslam/laser_features.h``).

A 2D scan (ranges and beam angles in the sensor frame, x forward, y left, angles
counter-clockwise) is segmented by range jumps; small clusters become point features with
the centre corrected for the visible surface (circle model), larger ones are split into
total-least-squares lines whose intersections give corner features. Every feature has a
(range, bearing) and its 2x2 covariance, ready for a range-bearing EKF update.

:func:`horizontal_slice` turns a 3D point cloud (a Velodyne revolution) into such a scan.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cslam_hil import _core

__all__ = [
    "LaserCorner",
    "LaserFeatureOptions",
    "LaserFeatures",
    "LaserLineFit",
    "LaserPoint",
    "extract_laser_features",
    "horizontal_slice",
    "laser_observations",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LaserFeatureOptions:
    """Mirror of ``cslam::LaserFeatureOptions``; see the header for each field's meaning."""

    min_range_m: float = 0.1
    """Returns closer than this are invalid (the scanner's own housing, spray), m."""
    max_range_m: float = 80.0
    """Returns at or beyond this are "no echo", m."""
    range_sigma_m: float = 0.03
    """Standard deviation of one range measurement, m."""
    bearing_sigma_rad: float = 0.002
    """Standard deviation of one beam's bearing, rad."""
    breakpoint_incidence_rad: float = 0.17
    """Grazing angle of the adaptive breakpoint detector: a surface seen more obliquely may
    break into separate clusters, rad."""
    max_missing_beams: int = 2
    """Returns separated by more beams without echo are in different clusters."""
    min_cluster_points: int = 3
    """Clusters with fewer returns are discarded as clutter (spray, wave tops)."""
    max_point_extent_m: float = 1.5
    """Clusters at most this long (first to last return) become point features, m."""
    flat_point_tolerance_m: float = 0.0
    """A small cluster within this distance of its end-to-end chord (and longer than four
    times it) is a piece of a flat surface, not a round object: no point feature, m
    (0 = keep every small cluster)."""
    circle_correction: bool = True
    """Push point features back by the visible-surface offset of a circle (pi R / 4)."""
    point_shape_sigma_fraction: float = 0.25
    """Standard deviation of the circle model's error, as a fraction of the correction."""
    line_split_distance_m: float = 0.15
    """Split-and-merge tolerance: largest distance of a return from its line, m."""
    min_line_points: int = 6
    """A line needs at least this many returns."""
    min_line_length_m: float = 1.0
    """A line needs at least this length, m."""
    min_corner_angle_rad: float = 0.5
    """Consecutive lines meeting at less than this angle give no corner, rad."""
    max_corner_gap_m: float = 0.5
    """The lines' adjacent ends must lie within this of their intersection, m."""

    def to_core(self) -> _core.LaserFeatureOptions:
        out = _core.LaserFeatureOptions()
        for f in dataclasses.fields(self):
            setattr(out, f.name, getattr(self, f.name))
        return out

    def validate(self) -> None:
        """Raise ValueError naming the first field out of range (the C++ check)."""
        self.to_core().validate()


@dataclass(frozen=True, slots=True)
class LaserPoint:
    """A small object (buoy, pile): centre corrected for the visible surface."""

    position_m: FloatArray
    range_m: float
    bearing_rad: float
    covariance_range_bearing: FloatArray
    covariance_xy: FloatArray
    radius_m: float
    first_beam: int
    last_beam: int


@dataclass(frozen=True, slots=True)
class LaserCorner:
    """The intersection of two consecutive lines of one cluster."""

    position_m: FloatArray
    range_m: float
    bearing_rad: float
    covariance_range_bearing: FloatArray
    covariance_xy: FloatArray
    corner_angle_rad: float
    first_beam: int
    last_beam: int


@dataclass(frozen=True, slots=True)
class LaserLineFit:
    """A line ``x cos(alpha) + y sin(alpha) = d`` with the covariance of (alpha, d)."""

    alpha_rad: float
    d_m: float
    covariance_alpha_d: FloatArray
    start_m: FloatArray
    end_m: FloatArray
    rms_residual_m: float
    first_beam: int
    last_beam: int


@dataclass(frozen=True, slots=True)
class LaserFeatures:
    """Everything extracted from one scan."""

    points: list[LaserPoint] = field(default_factory=list)
    corners: list[LaserCorner] = field(default_factory=list)
    lines: list[LaserLineFit] = field(default_factory=list)
    num_clusters: int = 0
    num_valid_returns: int = 0
    num_discarded_clusters: int = 0

    def range_bearing(self) -> tuple[FloatArray, FloatArray]:
        """All features (points, then corners) as ``(z (N, 2), R (N, 2, 2))``."""
        feats: list[LaserPoint | LaserCorner] = [*self.points, *self.corners]
        z = np.array([[f.range_m, f.bearing_rad] for f in feats], dtype=np.float64)
        cov = np.array([f.covariance_range_bearing for f in feats], dtype=np.float64)
        return z.reshape(-1, 2), cov.reshape(-1, 2, 2)


_CORE_OPTIONS: dict[LaserFeatureOptions, _core.LaserFeatureOptions] = {}


def _core_options(options: LaserFeatureOptions | None) -> _core.LaserFeatureOptions:
    opts = options if options is not None else LaserFeatureOptions()
    core_opts = _CORE_OPTIONS.get(opts)
    if core_opts is None:
        # The options are frozen: one conversion each (at 25 scans a second the field by
        # field copy showed), kept for the few distinct ones a process uses.
        if len(_CORE_OPTIONS) >= 64:
            _CORE_OPTIONS.clear()
        core_opts = _CORE_OPTIONS[opts] = opts.to_core()
    return core_opts


def laser_observations(
    ranges_m: npt.ArrayLike,
    angles_rad: npt.ArrayLike,
    sensor_in_body: npt.ArrayLike,
    options: LaserFeatureOptions | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The features of one scan as range-bearing observations from the body origin.

    ``sensor_in_body`` is the scanner's mount ``(x_m, y_m, yaw_rad)``. Returns ``z``
    ``(N, 2)`` rows ``[range_m, bearing_rad]`` and their covariances ``(N, 2, 2)``: points
    then corners, as :func:`extract_laser_features` orders them, each moved to the body
    frame (``p = mount (+) p_s``, ``C = R C_xy R^T``, then the polar Jacobian); a feature on
    the body origin is left out. One call into the core, no per-feature objects: what the
    estimator uses at the scanner's rate.
    """
    r = np.ascontiguousarray(ranges_m, dtype=np.float64).reshape(-1)
    a = np.ascontiguousarray(angles_rad, dtype=np.float64).reshape(-1)
    mount = np.asarray(sensor_in_body, dtype=np.float64).reshape(3)
    z, cov = _core.extract_laser_observations(r, a, _core_options(options), mount)
    return np.asarray(z, dtype=np.float64).reshape(-1, 2), cov


def extract_laser_features(
    ranges_m: npt.ArrayLike,
    angles_rad: npt.ArrayLike,
    options: LaserFeatureOptions | None = None,
) -> LaserFeatures:
    """Extract point and corner features from one scan.

    Non-finite ranges and ranges outside ``[min_range_m, max_range_m)`` are "no echo".
    Raises ValueError when the lengths differ or the angles are not strictly monotonic.
    """
    r = np.ascontiguousarray(ranges_m, dtype=np.float64).reshape(-1)
    a = np.ascontiguousarray(angles_rad, dtype=np.float64).reshape(-1)
    summary = _core.extract_laser_features(r, a, _core_options(options))
    points: list[LaserPoint] = []
    corners: list[LaserCorner] = []
    for f in summary.features:
        if f.is_corner:
            corners.append(
                LaserCorner(
                    position_m=np.asarray(f.position_m),
                    range_m=f.range_m,
                    bearing_rad=f.bearing_rad,
                    covariance_range_bearing=np.asarray(f.covariance_range_bearing),
                    covariance_xy=np.asarray(f.covariance_xy),
                    corner_angle_rad=f.corner_angle_rad,
                    first_beam=f.first_beam,
                    last_beam=f.last_beam,
                )
            )
        else:
            points.append(
                LaserPoint(
                    position_m=np.asarray(f.position_m),
                    range_m=f.range_m,
                    bearing_rad=f.bearing_rad,
                    covariance_range_bearing=np.asarray(f.covariance_range_bearing),
                    covariance_xy=np.asarray(f.covariance_xy),
                    radius_m=f.radius_m,
                    first_beam=f.first_beam,
                    last_beam=f.last_beam,
                )
            )
    lines = [
        LaserLineFit(
            alpha_rad=ln.alpha_rad,
            d_m=ln.d_m,
            covariance_alpha_d=np.asarray(ln.covariance_alpha_d),
            start_m=np.asarray(ln.start_m),
            end_m=np.asarray(ln.end_m),
            rms_residual_m=ln.rms_residual_m,
            first_beam=ln.first_beam,
            last_beam=ln.last_beam,
        )
        for ln in summary.lines
    ]
    return LaserFeatures(
        points=points,
        corners=corners,
        lines=lines,
        num_clusters=len(summary.clusters),
        num_valid_returns=summary.num_valid_returns,
        num_discarded_clusters=summary.num_discarded_clusters,
    )


def horizontal_slice(
    points_xyz_m: npt.ArrayLike,
    max_abs_z_m: float = 0.5,
    angular_step_rad: float = np.deg2rad(0.4),
) -> tuple[FloatArray, FloatArray]:
    """A 2D scan from a 3D cloud (sensor frame): the nearest return per azimuth bin.

    Keeps points with ``|z| <= max_abs_z_m`` (the band around the scanner's horizon, where
    a surface craft sees hulls, piers and buoys above the water), bins them by azimuth in
    ``angular_step_rad`` bins centred on -pi + k step and returns ``(ranges_m, angles_rad)``
    with the bin centres as angles and ``inf`` where a bin is empty.
    """
    pts = np.asarray(points_xyz_m, dtype=np.float64).reshape(-1, 3)
    if not angular_step_rad > 0.0:
        raise ValueError("angular_step_rad must be > 0")
    n_bins = int(np.ceil(2.0 * np.pi / angular_step_rad))
    step = 2.0 * np.pi / n_bins
    # Bin k is centred on -pi + k step (k = 0 .. n-1), so straight ahead is a bin centre.
    angles: FloatArray = -np.pi + np.arange(n_bins, dtype=np.float64) * step
    ranges: FloatArray = np.full(n_bins, np.inf, dtype=np.float64)
    band = pts[np.abs(pts[:, 2]) <= max_abs_z_m]
    if band.size:
        rho = np.hypot(band[:, 0], band[:, 1])
        az = np.arctan2(band[:, 1], band[:, 0])
        idx = np.rint((az + np.pi) / step).astype(np.int64) % n_bins
        np.minimum.at(ranges, idx, rho)
    return ranges, angles
