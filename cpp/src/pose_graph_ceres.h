// The Ceres pieces of the pose-graph solver (pose_graph.cc), shared with the batch smoother
// (batch_smoother.cc) so both parametrize SE(2) and build robust losses one way: the group
// operations on raw parameter blocks, the relative-pose cost, the right-perturbation
// manifold X (+) d = X Exp(d) (GTSAM's retraction) and the robust kernels. Internal: this
// header includes Ceres and stays out of cpp/include.
#pragma once

#include <ceres/ceres.h>

#include <Eigen/Core>
#include <cmath>
#include <memory>

#include "cslam/pose_graph.h"
#include "cslam/se2.h"
#include "cslam/se3.h"

namespace cslam::internal {

// ----- SE(2) pieces -------------------------------------------------------------------

// Inverse of the right Jacobian of SE(2) (Sola et al. 2018, Eq. 163, inverted blockwise):
// Log(X Exp(d)) ~= Log(X) + Jr^-1(Log(X)) d.
inline Matrix3 RightJacobianInverse2(const Tangent2& tau) {
  const double w = tau.z();
  const double r1 = tau.x();
  const double r2 = tau.y();
  double a, b, c1, c2;  // Jr = [a b c1; -b a c2; 0 0 1]
  if (std::abs(w) < 1e-5) {
    a = 1.0 - w * w / 6.0;
    b = w / 2.0;
    c1 = -r2 / 2.0 + w * r1 / 6.0;
    c2 = r1 / 2.0 + w * r2 / 6.0;
  } else {
    const double s = std::sin(w);
    const double co = std::cos(w);
    a = s / w;
    b = (1.0 - co) / w;
    c1 = (w * r1 - r2 + r2 * co - r1 * s) / (w * w);
    c2 = (r1 + w * r2 - r1 * co - r2 * s) / (w * w);
  }
  const double det = a * a + b * b;
  Matrix3 out;
  // A^-1 = [a -b; b a] / det; top-right = -A^-1 (c1, c2).
  out << a / det, -b / det, -(a * c1 - b * c2) / det,  //
      b / det, a / det, -(b * c1 + a * c2) / det,      //
      0.0, 0.0, 1.0;
  return out;
}

struct Se2Ops {
  static Pose2 Get(const double* p) { return Pose2(p[0], p[1], p[2]); }
  static void Set(const Pose2& x, double* p) {
    p[0] = x.x();
    p[1] = x.y();
    p[2] = WrapAngle(x.z());
  }
  static Pose2 Normalized(const Pose2& x) { return Pose2(x.x(), x.y(), WrapAngle(x.z())); }
  static bool Finite(const Pose2& x) { return x.allFinite(); }
  // r = Log(Z^-1 Xi^-1 Xj) and its Jacobians for right perturbations of Xi and Xj.
  static Tangent2 Residual(const Pose2& Z, const Pose2& xi, const Pose2& xj, Matrix3* J_r_xi,
                           Matrix3* J_r_xj) {
    const Pose2 H = Between(xi, xj);
    const Tangent2 r = Log(Between(Z, H));
    if (J_r_xi != nullptr) {
      const Matrix3 Jinv = RightJacobianInverse2(r);
      *J_r_xj = Jinv;
      *J_r_xi = -Jinv * Adjoint(Inverse(H));
    }
    return r;
  }
};

// ----- SE(3) pieces -------------------------------------------------------------------

struct Se3Ops {
  static Pose3 Get(const double* p) {
    return Pose3(Eigen::Quaterniond(p[6], p[3], p[4], p[5]), Eigen::Vector3d(p[0], p[1], p[2]));
  }
  static void Set(const Pose3& x, double* p) {
    p[0] = x.translation.x();
    p[1] = x.translation.y();
    p[2] = x.translation.z();
    p[3] = x.rotation.x();
    p[4] = x.rotation.y();
    p[5] = x.rotation.z();
    p[6] = x.rotation.w();
  }
  static Pose3 Normalized(const Pose3& x) {
    // Unit to double precision already: leave the bits alone (exact file round trips).
    const double n = x.rotation.norm();
    if (std::abs(n - 1.0) <= 1e-15) return x;
    return Pose3(Eigen::Quaterniond(x.rotation.coeffs() / n), x.translation);
  }
  static bool Finite(const Pose3& x) {
    return x.translation.allFinite() && x.rotation.coeffs().allFinite() &&
           x.rotation.coeffs().norm() > 0.0;
  }
  static Tangent3 Residual(const Pose3& Z, const Pose3& xi, const Pose3& xj, Matrix6* J_r_xi,
                           Matrix6* J_r_xj) {
    const Pose3 H = Between(xi, xj);
    const Tangent3 r = Log(Between(Z, H));
    if (J_r_xi != nullptr) {
      const Matrix6 Jinv = RightJacobianInverse(r);
      *J_r_xj = Jinv;
      *J_r_xi = -Jinv * Adjoint(Inverse(H));
    }
    return r;
  }
};

template <class G>
struct OpsOf;
template <>
struct OpsOf<Se2Group> {
  using Type = Se2Ops;
};
template <>
struct OpsOf<Se3Group> {
  using Type = Se3Ops;
};

// ----- Ceres glue ---------------------------------------------------------------------

// Residual S r with S^T S = Omega. The cost returns Jacobians that are already those of the
// right perturbation (in the first kDof columns); the manifold's PlusJacobian is the
// matching selection [I; 0], so Ceres' product J * PlusJacobian is the exact tangent
// Jacobian without a chain rule through quaternion coordinates.
template <class G>
class EdgeCost final : public ceres::CostFunction {
 public:
  using Ops = typename OpsOf<G>::Type;
  static constexpr int kDof = G::kDof;
  static constexpr int kParams = PoseGraph<G>::kParams;
  using Mat = Eigen::Matrix<double, kDof, kDof>;

  EdgeCost(const typename G::Pose& Z, const Mat& S) : Z_(Z), S_(S) {
    set_num_residuals(kDof);
    mutable_parameter_block_sizes()->assign({kParams, kParams});
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const auto xi = Ops::Get(parameters[0]);
    const auto xj = Ops::Get(parameters[1]);
    Eigen::Map<Eigen::Matrix<double, kDof, 1>> res(residuals);
    if (jacobians == nullptr) {
      res = S_ * Ops::Residual(Z_, xi, xj, nullptr, nullptr);
      return true;
    }
    Mat J_i, J_j;
    res = S_ * Ops::Residual(Z_, xi, xj, &J_i, &J_j);
    using JacMap = Eigen::Map<Eigen::Matrix<double, kDof, kParams, Eigen::RowMajor>>;
    if (jacobians[0] != nullptr) {
      JacMap J(jacobians[0]);
      J.template leftCols<kDof>() = S_ * J_i;
      if constexpr (kParams > kDof) J.template rightCols<kParams - kDof>().setZero();
    }
    if (jacobians[1] != nullptr) {
      JacMap J(jacobians[1]);
      J.template leftCols<kDof>() = S_ * J_j;
      if constexpr (kParams > kDof) J.template rightCols<kParams - kDof>().setZero();
    }
    return true;
  }

 private:
  typename G::Pose Z_;
  Mat S_;
};

// X (+) d = X * Exp(d), GTSAM's retraction for Pose2 and Pose3 (exact exponential map).
template <class G>
class RightPerturbationManifold final : public ceres::Manifold {
 public:
  using Ops = typename OpsOf<G>::Type;
  static constexpr int kDof = G::kDof;
  static constexpr int kParams = PoseGraph<G>::kParams;

  int AmbientSize() const override { return kParams; }
  int TangentSize() const override { return kDof; }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    const Eigen::Matrix<double, kDof, 1> d =
        Eigen::Map<const Eigen::Matrix<double, kDof, 1>>(delta);
    Ops::Set(Ops::Normalized(Compose(Ops::Get(x), Exp(d))), x_plus_delta);
    return true;
  }
  bool PlusJacobian(const double*, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, kParams, kDof, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    J.template topRows<kDof>().setIdentity();
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    Eigen::Map<Eigen::Matrix<double, kDof, 1>> out(y_minus_x);
    out = Log(Between(Ops::Get(x), Ops::Get(y)));
    return true;
  }
  bool MinusJacobian(const double*, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, kDof, kParams, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    J.template leftCols<kDof>().setIdentity();
    return true;
  }
};

// Dynamic covariance scaling as a loss of s = r^T Omega r (Agarwal et al. 2013): the
// closed-form optimum of switchable constraints. rho(s) = s up to Phi, then
// Phi (3s - Phi) / (Phi + s), so rho'(s) = (2 Phi / (Phi + s))^2, the squared DCS scale.
class DcsLoss final : public ceres::LossFunction {
 public:
  explicit DcsLoss(double phi) : phi_(phi) {}
  void Evaluate(double s, double rho[3]) const override {
    if (s <= phi_) {
      rho[0] = s;
      rho[1] = 1.0;
      rho[2] = 0.0;
      return;
    }
    const double d = phi_ + s;
    rho[0] = phi_ * (3.0 * s - phi_) / d;
    rho[1] = 4.0 * phi_ * phi_ / (d * d);
    rho[2] = -8.0 * phi_ * phi_ / (d * d * d);
  }

 private:
  double phi_;
};

inline std::unique_ptr<ceres::LossFunction> MakeLoss(const RobustLoss& loss) {
  switch (loss.kernel) {
    case RobustKernel::kNone:
      return nullptr;
    case RobustKernel::kHuber:
      return std::make_unique<ceres::HuberLoss>(loss.width);
    case RobustKernel::kCauchy:
      return std::make_unique<ceres::CauchyLoss>(loss.width);
    case RobustKernel::kDcs:
      return std::make_unique<DcsLoss>(loss.width);
  }
  return nullptr;
}

// The stopping rule and threads, which PoseGraphOptions and SmootherOptions both carry
// under the same names.
template <class CoreOptions>
void SetStoppingOptions(const CoreOptions& o, ceres::Solver::Options* so) {
  so->max_num_iterations = o.max_iterations;
  so->function_tolerance = o.function_tolerance;
  so->gradient_tolerance = o.gradient_tolerance;
  so->parameter_tolerance = o.parameter_tolerance;
  so->initial_trust_region_radius = o.initial_trust_region_radius;
  so->max_solver_time_in_seconds = o.max_solve_seconds;
  so->num_threads = o.num_threads;
}

// How a solve ended, in the core's terms.
inline Termination TerminationOf(const ceres::Solver::Summary& summary) {
  switch (summary.termination_type) {
    case ceres::CONVERGENCE:
      return Termination::kConverged;
    case ceres::NO_CONVERGENCE:
      return Termination::kMaxIterations;
    default:
      return Termination::kFailure;
  }
}

// The outcome both solvers report from Ceres' summary under the same names.
template <class CoreSummary>
void SetOutcome(const ceres::Solver::Summary& cs, CoreSummary* summary) {
  summary->initial_cost = cs.initial_cost;
  summary->final_cost = cs.final_cost;
  summary->iterations = cs.num_successful_steps + cs.num_unsuccessful_steps;
  summary->successful_iterations = cs.num_successful_steps;
  summary->message = cs.message;
  summary->termination = TerminationOf(cs);
}

// ceres::Solve with the Jacobian, CHOLMOD (OpenMP) and OpenBLAS threads all bounded by
// num_threads, restored afterwards (pose_graph.cc says why each is needed).
void SolveWithThreads(const ceres::Solver::Options& options, int num_threads,
                      ceres::Problem* problem, ceres::Solver::Summary* summary);

}  // namespace cslam::internal
