"""
cslam-hil C++ core (private: import cslam_hil.core instead).
"""
from __future__ import annotations
import numpy
import numpy.typing
import typing
__all__: list[str] = ['BuildInfo', 'SelfCheckSummary', 'build_info', 'se2_between', 'se2_between_batch', 'se2_compose', 'se2_compose_batch', 'se2_exp', 'se2_inverse', 'se2_inverse_transform_point', 'se2_log', 'se2_transform_point', 'se2_transform_points', 'se2_wrap_angle', 'se2_wrap_angles', 'solve_self_check']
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
def build_info() -> BuildInfo:
    """
    Versions and capabilities the core was built with.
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
