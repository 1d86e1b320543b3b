"""
cslam-hil C++ core (private: import cslam_hil.core instead).
"""
from __future__ import annotations
import numpy
import numpy.typing
import typing
__all__: list[str] = ['BuildInfo', 'LaserCluster', 'LaserFeature', 'LaserFeatureOptions', 'LaserFeatureSummary', 'LaserLine', 'SelfCheckSummary', 'build_info', 'extract_laser_features', 'se2_between', 'se2_between_batch', 'se2_compose', 'se2_compose_batch', 'se2_exp', 'se2_inverse', 'se2_inverse_transform_point', 'se2_log', 'se2_transform_point', 'se2_transform_points', 'se2_wrap_angle', 'se2_wrap_angles', 'solve_self_check']
class BuildInfo:
    @property
    def ceres_has_eigen_sparse(self) -> bool:
        ...
    @property
    def ceres_has_schur_specializations(self) -> bool:
        ...
    @property
    def ceres_has_suitesparse(self) -> bool:
        ...
    @property
    def ceres_version(self) -> str:
        ...
    @property
    def core_version(self) -> str:
        ...
    @property
    def eigen_version(self) -> str:
        ...
class SelfCheckSummary:
    @property
    def converged(self) -> bool:
        ...
    @property
    def final_cost(self) -> float:
        ...
    @property
    def initial_cost(self) -> float:
        ...
    @property
    def iterations(self) -> int:
        ...
    @property
    def linear_solver(self) -> str:
        ...
    @property
    def max_pose_error(self) -> float:
        ...
    @property
    def message(self) -> str:
        ...
    @property
    def sparse_library(self) -> str:
        ...
class LaserFeatureOptions:
    circle_correction: bool
    def __init__(self) -> None:
        ...
    def validate(self) -> None:
        ...
    @property
    def bearing_sigma_rad(self) -> float:
        ...
    @bearing_sigma_rad.setter
    def bearing_sigma_rad(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def breakpoint_incidence_rad(self) -> float:
        ...
    @breakpoint_incidence_rad.setter
    def breakpoint_incidence_rad(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def line_split_distance_m(self) -> float:
        ...
    @line_split_distance_m.setter
    def line_split_distance_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_corner_gap_m(self) -> float:
        ...
    @max_corner_gap_m.setter
    def max_corner_gap_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_missing_beams(self) -> int:
        ...
    @max_missing_beams.setter
    def max_missing_beams(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def max_point_extent_m(self) -> float:
        ...
    @max_point_extent_m.setter
    def max_point_extent_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_range_m(self) -> float:
        ...
    @max_range_m.setter
    def max_range_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_cluster_points(self) -> int:
        ...
    @min_cluster_points.setter
    def min_cluster_points(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_corner_angle_rad(self) -> float:
        ...
    @min_corner_angle_rad.setter
    def min_corner_angle_rad(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_line_length_m(self) -> float:
        ...
    @min_line_length_m.setter
    def min_line_length_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_line_points(self) -> int:
        ...
    @min_line_points.setter
    def min_line_points(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def min_range_m(self) -> float:
        ...
    @min_range_m.setter
    def min_range_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def point_shape_sigma_fraction(self) -> float:
        ...
    @point_shape_sigma_fraction.setter
    def point_shape_sigma_fraction(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def range_sigma_m(self) -> float:
        ...
    @range_sigma_m.setter
    def range_sigma_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class LaserFeature:
    @property
    def bearing_rad(self) -> float:
        ...
    @property
    def corner_angle_rad(self) -> float:
        ...
    @property
    def covariance_range_bearing(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 2]"]:
        ...
    @property
    def covariance_xy(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 2]"]:
        ...
    @property
    def first_beam(self) -> int:
        ...
    @property
    def is_corner(self) -> bool:
        ...
    @property
    def last_beam(self) -> int:
        ...
    @property
    def position_m(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"]:
        ...
    @property
    def radius_m(self) -> float:
        ...
    @property
    def range_m(self) -> float:
        ...
class LaserLine:
    @property
    def alpha_rad(self) -> float:
        ...
    @property
    def cluster(self) -> int:
        ...
    @property
    def covariance_alpha_d(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 2]"]:
        ...
    @property
    def d_m(self) -> float:
        ...
    @property
    def end_m(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"]:
        ...
    @property
    def first_beam(self) -> int:
        ...
    @property
    def last_beam(self) -> int:
        ...
    @property
    def rms_residual_m(self) -> float:
        ...
    @property
    def start_m(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"]:
        ...
class LaserCluster:
    @property
    def first_beam(self) -> int:
        ...
    @property
    def last_beam(self) -> int:
        ...
    @property
    def num_points(self) -> int:
        ...
class LaserFeatureSummary:
    @property
    def clusters(self) -> list[LaserCluster]:
        ...
    @property
    def features(self) -> list[LaserFeature]:
        ...
    @property
    def lines(self) -> list[LaserLine]:
        ...
    @property
    def num_discarded_clusters(self) -> int:
        ...
    @property
    def num_valid_returns(self) -> int:
        ...
def build_info() -> BuildInfo:
    """
    Versions and capabilities the core was built with.
    """
def extract_laser_features(ranges_m: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 1]"], angles_rad: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 1]"], options: LaserFeatureOptions) -> LaserFeatureSummary:
    """
    Point and corner features of one 2D scan (see cpp/include/cslam/laser_features.h).
    """
def se2_between(a: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], b: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]]:
    """
    ((-) a (+) b, J_out_a, J_out_b)
    """
def se2_between_batch(a: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]", "flags.c_contiguous"], b: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]", "flags.c_contiguous"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]"]:
    ...
def se2_compose(a: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], b: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]]:
    """
    (a (+) b, J_out_a, J_out_b)
    """
def se2_compose_batch(a: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]", "flags.c_contiguous"], b: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]", "flags.c_contiguous"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 3]"]:
    ...
def se2_exp(tau: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]]:
    """
    (Exp(tau), J_out_tau)
    """
def se2_inverse(a: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]]:
    """
    ((-) a, J_out_a)
    """
def se2_inverse_transform_point(a: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], point: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[2, 1]"]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 3]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 2]"]]:
    """
    ((-) a (+) point, J_out_a, J_out_point)
    """
def se2_log(pose: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]]:
    """
    (Log(pose), J_out_pose)
    """
def se2_transform_point(a: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], point: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[2, 1]"]) -> tuple[typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 1]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 3]"], typing.Annotated[numpy.typing.NDArray[numpy.float64], "[2, 2]"]]:
    """
    (a (+) point, J_out_a, J_out_point)
    """
def se2_transform_points(a: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], points: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]", "flags.c_contiguous"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 2]"]:
    ...
def se2_wrap_angle(angle_rad: typing.SupportsFloat | typing.SupportsIndex) -> float:
    ...
def se2_wrap_angles(angles_rad: typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, 1]"]:
    ...
def solve_self_check() -> SelfCheckSummary:
    """
    Solve a small SE(2) pose graph with Ceres and check the known optimum.
    """
