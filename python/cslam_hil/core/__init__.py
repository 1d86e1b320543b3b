"""Typed Python wrappers over the C++ core (``cslam_hil._core``): what users import.

One module per part of the core (``se2``, ``build_info``, ...); this package re-exports
their public names so ``from cslam_hil import core; core.compose(...)`` works.
"""

from cslam_hil.core.build_info import BuildInfo, SelfCheck, build_info, self_check
from cslam_hil.core.ekf import (
    AssociationMode,
    EkfSlam,
    EkfSlamOptions,
    EventKind,
    RunResult,
    UpdateResult,
    chi_square_cdf,
    chi_square_quantile,
)
from cslam_hil.core.laser_features import (
    LaserCorner,
    LaserFeatureOptions,
    LaserFeatures,
    LaserLineFit,
    LaserPoint,
    extract_laser_features,
    horizontal_slice,
)
from cslam_hil.core.se2 import (
    between,
    between_jacobians,
    compose,
    compose_jacobians,
    exp,
    exp_jacobians,
    inverse,
    inverse_jacobians,
    inverse_transform_point,
    log,
    log_jacobians,
    transform_point,
    transform_point_jacobians,
    wrap_angle,
)

__all__ = [
    "AssociationMode",
    "BuildInfo",
    "EkfSlam",
    "EkfSlamOptions",
    "EventKind",
    "LaserCorner",
    "LaserFeatureOptions",
    "LaserFeatures",
    "LaserLineFit",
    "LaserPoint",
    "RunResult",
    "SelfCheck",
    "UpdateResult",
    "between",
    "between_jacobians",
    "build_info",
    "chi_square_cdf",
    "chi_square_quantile",
    "compose",
    "compose_jacobians",
    "exp",
    "exp_jacobians",
    "extract_laser_features",
    "horizontal_slice",
    "inverse",
    "inverse_jacobians",
    "inverse_transform_point",
    "log",
    "log_jacobians",
    "self_check",
    "transform_point",
    "transform_point_jacobians",
    "wrap_angle",
]
