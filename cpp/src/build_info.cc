#include "cslam/build_info.h"

#include <ceres/ceres.h>
#include <ceres/version.h>
#include <dlfcn.h>

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cctype>
#include <climits>
#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

#include "cslam/se2.h"

#ifndef CSLAM_VERSION
#define CSLAM_VERSION "unknown"
#endif

namespace cslam {
namespace {

// r = Log(Z^-1 (+) (-)X_i (+) X_j) reduced to (dx, dy, wrap(dpsi)) of Between(Z, Between(X_i,
// X_j)); numeric differentiation suffices for a self check of eight poses.
struct RelativePoseError {
  explicit RelativePoseError(const Pose2& z) : z_(z) {}
  bool operator()(const double* xi, const double* xj, double* residual) const {
    const Pose2 d = Between(Pose2(xi[0], xi[1], xi[2]), Pose2(xj[0], xj[1], xj[2]));
    const Pose2 r = Between(z_, d);
    residual[0] = r.x();
    residual[1] = r.y();
    residual[2] = r.z();
    return true;
  }
  Pose2 z_;
};

// The file that defines the object at `address`, symlinks resolved; "" if unknown.
std::string LibraryOf(const void* address) {
  Dl_info info;
  if (dladdr(address, &info) == 0 || info.dli_fname == nullptr) return "";
  char resolved[PATH_MAX];
  if (realpath(info.dli_fname, resolved) != nullptr) return resolved;
  return info.dli_fname;
}

std::string VendorOf(const std::string& path) {
  std::string lower = path;
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (lower.find("openblas") != std::string::npos) return "OpenBLAS";
  // ATLAS's Fortran interface is libf77blas, outside the atlas/ alternative directory.
  if (lower.find("atlas") != std::string::npos || lower.find("f77blas") != std::string::npos) {
    return "ATLAS";
  }
  if (lower.find("mkl") != std::string::npos) return "MKL";
  if (lower.find("blis") != std::string::npos) return "BLIS";
  if (lower.find("libblas") != std::string::npos) return "reference";
  return "unknown";
}

}  // namespace

// Fortran BLAS/LAPACK entry points CHOLMOD calls; only their addresses are taken. Referring
// to them here also binds them in the order the core links its libraries (CMakeLists.txt).
extern "C" void dgemm_();
extern "C" void dpotrf_();

BuildInfo GetBuildInfo() {
  BuildInfo info;
  info.core_version = CSLAM_VERSION;
  info.eigen_version = std::to_string(EIGEN_WORLD_VERSION) + "." +
                       std::to_string(EIGEN_MAJOR_VERSION) + "." +
                       std::to_string(EIGEN_MINOR_VERSION);
  info.ceres_version = CERES_VERSION_STRING;
  info.ceres_has_suitesparse =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE);
  info.ceres_has_eigen_sparse =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE);
#ifdef CERES_RESTRICT_SCHUR_SPECIALIZATION
  info.ceres_has_schur_specializations = false;
#else
  info.ceres_has_schur_specializations = true;
#endif
  info.blas_library = LibraryOf(reinterpret_cast<const void*>(&dgemm_));
  info.lapack_library = LibraryOf(reinterpret_cast<const void*>(&dpotrf_));
  info.blas_vendor = VendorOf(info.blas_library);
  return info;
}

SelfCheckSummary SolveSelfCheck() {
  constexpr int kNodes = 8;
  constexpr double kPi = 3.14159265358979323846;
  // Truth: a square of side 10 m walked anticlockwise, two poses per side.
  std::vector<Pose2> truth;
  for (int i = 0; i < kNodes; ++i) {
    const int side = i / 2;
    const double along = (i % 2) * 5.0;
    const double psi = WrapAngle(side * kPi / 2);
    const Point2 corners[4] = {Point2(0, 0), Point2(10, 0), Point2(10, 10), Point2(0, 10)};
    const Point2 p = corners[side] + Rotation(psi) * Point2(along, 0.0);
    truth.emplace_back(p.x(), p.y(), psi);
  }
  std::vector<std::array<double, 3>> x(kNodes);
  for (int i = 0; i < kNodes; ++i) {
    // Deterministic perturbation, growing along the chain like drift.
    x[i] = {truth[i].x() + 0.3 * i, truth[i].y() - 0.2 * i, truth[i].z() + 0.05 * i};
  }
  x[0] = {truth[0].x(), truth[0].y(), truth[0].z()};

  ceres::Problem problem;
  for (int i = 0; i < kNodes; ++i) {
    const int j = (i + 1) % kNodes;
    auto* cost = new ceres::NumericDiffCostFunction<RelativePoseError, ceres::CENTRAL, 3, 3, 3>(
        new RelativePoseError(Between(truth[i], truth[j])));
    problem.AddResidualBlock(cost, nullptr, x[i].data(), x[j].data());
  }
  problem.SetParameterBlockConstant(x[0].data());

  ceres::Solver::Options options;
  options.minimizer_type = ceres::TRUST_REGION;
  options.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  options.sparse_linear_algebra_library_type =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ? ceres::SUITE_SPARSE
                                                                            : ceres::EIGEN_SPARSE;
  options.max_num_iterations = 100;
  options.function_tolerance = 1e-14;
  options.gradient_tolerance = 1e-14;
  options.parameter_tolerance = 1e-14;
  options.num_threads = 1;
  options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);

  SelfCheckSummary out;
  out.initial_cost = summary.initial_cost;
  out.final_cost = summary.final_cost;
  out.iterations = static_cast<int>(summary.iterations.size()) - 1;
  out.linear_solver = ceres::LinearSolverTypeToString(summary.linear_solver_type_used);
  out.sparse_library =
      ceres::SparseLinearAlgebraLibraryTypeToString(options.sparse_linear_algebra_library_type);
  out.message = summary.message;
  for (int i = 0; i < kNodes; ++i) {
    const Pose2 xi(x[i][0], x[i][1], x[i][2]);
    const Pose2 d = xi - truth[i];
    out.max_pose_error = std::max(out.max_pose_error, std::max(d.head<2>().cwiseAbs().maxCoeff(),
                                                               std::abs(WrapAngle(d.z()))));
  }
  out.converged = summary.termination_type == ceres::CONVERGENCE && out.max_pose_error < 1e-6 &&
                  out.final_cost < 1e-12;
  return out;
}

}  // namespace cslam
