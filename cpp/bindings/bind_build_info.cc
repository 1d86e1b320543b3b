#include <pybind11/pybind11.h>

#include "bindings.h"
#include "cslam/build_info.h"

namespace py = pybind11;

namespace cslam::bindings {

void BindBuildInfo(py::module_& m) {
  py::class_<BuildInfo>(m, "BuildInfo")
      .def_readonly("core_version", &BuildInfo::core_version)
      .def_readonly("eigen_version", &BuildInfo::eigen_version)
      .def_readonly("ceres_version", &BuildInfo::ceres_version)
      .def_readonly("ceres_has_suitesparse", &BuildInfo::ceres_has_suitesparse)
      .def_readonly("ceres_has_eigen_sparse", &BuildInfo::ceres_has_eigen_sparse)
      .def_readonly("ceres_has_schur_specializations", &BuildInfo::ceres_has_schur_specializations)
      .def_readonly("blas_library", &BuildInfo::blas_library)
      .def_readonly("lapack_library", &BuildInfo::lapack_library)
      .def_readonly("blas_vendor", &BuildInfo::blas_vendor);
  m.def("build_info", &GetBuildInfo, "Versions and capabilities the core was built with.");

  py::class_<SelfCheckSummary>(m, "SelfCheckSummary")
      .def_readonly("converged", &SelfCheckSummary::converged)
      .def_readonly("initial_cost", &SelfCheckSummary::initial_cost)
      .def_readonly("final_cost", &SelfCheckSummary::final_cost)
      .def_readonly("max_pose_error", &SelfCheckSummary::max_pose_error)
      .def_readonly("iterations", &SelfCheckSummary::iterations)
      .def_readonly("linear_solver", &SelfCheckSummary::linear_solver)
      .def_readonly("sparse_library", &SelfCheckSummary::sparse_library)
      .def_readonly("message", &SelfCheckSummary::message);
  m.def(
      "solve_self_check",
      []() {
        py::gil_scoped_release release;
        return SolveSelfCheck();
      },
      "Solve a small SE(2) pose graph with Ceres and check the known optimum.");
}

}  // namespace cslam::bindings
