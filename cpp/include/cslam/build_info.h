// What the core was built with, and a live check that its solver works, for
// `cslam-hil doctor`. No I/O: the caller prints.
#pragma once

#include <string>

namespace cslam {

struct BuildInfo {
  std::string core_version;             // cslam-hil core version (the CMake project version).
  std::string eigen_version;            // Eigen's version, e.g. "3.4.0".
  std::string ceres_version;            // Ceres Solver's version, e.g. "2.1.0".
  bool ceres_has_suitesparse = false;   // Ceres was built with SuiteSparse (CHOLMOD).
  bool ceres_has_eigen_sparse = false;  // Ceres can use Eigen's sparse Cholesky.
  bool ceres_has_schur_specializations = false;  // Ceres's template Schur specializations.
  // The BLAS and LAPACK that CHOLMOD's supernodal factorization calls: the files that
  // provide dgemm_ and dpotrf_ in the core's symbol scope (symlinks resolved), and the
  // vendor read from the BLAS file name ("OpenBLAS", "ATLAS", "MKL", "BLIS", "reference"
  // or "unknown").
  std::string blas_library;
  std::string lapack_library;
  std::string blas_vendor;
};

BuildInfo GetBuildInfo();

// Result of SolveSelfCheck(): a small 2D pose graph solved by Ceres.
struct SelfCheckSummary {
  bool converged = false;       // Ceres reported CONVERGENCE and the known optimum was reached.
  double initial_cost = 0.0;    // 0.5 * sum r^T Omega r at the perturbed start.
  double final_cost = 0.0;      // Same, at the solution.
  double max_pose_error = 0.0;  // Largest |x - x_true| over the nodes (m or rad).
  int iterations = 0;           // Levenberg-Marquardt iterations Ceres used.
  std::string linear_solver;    // The linear solver used, e.g. "SPARSE_NORMAL_CHOLESKY".
  std::string sparse_library;   // The sparse library used, e.g. "SUITE_SPARSE".
  std::string message;          // Ceres's termination message.
};

// Solves a closed square loop of 8 SE(2) poses (exact odometry and one loop closure,
// first pose fixed) from a perturbed start with Levenberg-Marquardt and the sparse
// normal Cholesky of SuiteSparse when Ceres has it, and checks the known optimum.
SelfCheckSummary SolveSelfCheck();

}  // namespace cslam
