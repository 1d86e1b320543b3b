#include "validation.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <stdexcept>

namespace cslam {

void Require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument(what);
}

void RequirePositive(double v, const std::string& name) {
  if (!Positive(v))
    throw std::invalid_argument(name + " must be finite and > 0, got " + std::to_string(v));
}

void RequireCovariance(const Eigen::MatrixXd& C, const std::string& what,
                       Definiteness definiteness) {
  Require(C.allFinite(), what + ": must be finite");
  if (C.size() == 0) return;
  const double scale = 1.0 + C.cwiseAbs().maxCoeff();
  Require((C - C.transpose()).cwiseAbs().maxCoeff() <= 1e-9 * scale, what + ": must be symmetric");
  const double tol = -1e-12 * scale;
  switch (definiteness) {
    case Definiteness::kNonNegativeDiagonal:
      Require((C.diagonal().array() >= tol).all(), what + ": must have non-negative variances");
      return;
    case Definiteness::kSemidefinite: {
      const Eigen::LDLT<Eigen::MatrixXd> ldlt(C);
      Require(ldlt.info() == Eigen::Success && ldlt.vectorD().minCoeff() >= tol,
              what + ": must be positive semi-definite");
      return;
    }
    case Definiteness::kDefinite: {
      const Eigen::LDLT<Eigen::MatrixXd> ldlt(C);
      Require(ldlt.info() == Eigen::Success && ldlt.vectorD().minCoeff() > 0.0,
              what + ": must be positive definite");
      return;
    }
  }
}

bool SymmetricPositiveDefinite2(const Eigen::Matrix2d& C) {
  return std::abs(C(0, 1) - C(1, 0)) <= 1e-12 * (std::abs(C(0, 0)) + std::abs(C(1, 1))) &&
         C(0, 0) > 0.0 && C.determinant() > 0.0;
}

}  // namespace cslam
