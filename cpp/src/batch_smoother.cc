#include "cslam/batch_smoother.h"

#include <ceres/ceres.h>

#include <Eigen/Cholesky>
#include <chrono>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>

#include "cslam/range_bearing.h"
#include "pose_graph_ceres.h"
#include "validation.h"

namespace cslam {
namespace {

using internal::EdgeCost;
using internal::MakeLoss;
using internal::RightJacobianInverse2;
using internal::RightPerturbationManifold;

using Clock = std::chrono::steady_clock;

// d t(X Exp(d)) / d d = [R(psi) 0] and d psi / d d = [0 0 1]: the right-perturbation
// Jacobian is the coordinate Jacobian times blockdiag(R(psi), 1).
Matrix3 RightToCoordinates(double psi) {
  Matrix3 m = Matrix3::Identity();
  m.topLeftCorner<2, 2>() = Rotation(psi);
  return m;
}

// Upper S with S^T S = Omega, after symmetrizing; throws unless Omega is positive definite.
template <int N>
Eigen::Matrix<double, N, N> SqrtInformation(const Eigen::Matrix<double, N, N>& information,
                                            const char* what) {
  if (!information.allFinite()) throw std::invalid_argument(std::string(what) + " not finite");
  const Eigen::Matrix<double, N, N> omega = 0.5 * (information + information.transpose());
  Eigen::LLT<Eigen::Matrix<double, N, N>> llt(omega);
  if (llt.info() != Eigen::Success) {
    throw std::invalid_argument(std::string(what) + " is not positive definite");
  }
  return llt.matrixU();
}

class PriorCost final : public ceres::SizedCostFunction<3, 3> {
 public:
  PriorCost(const Pose2& mean, const Matrix3& S) : mean_(mean), S_(S) {}
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const Pose2 x(parameters[0][0], parameters[0][1], parameters[0][2]);
    Eigen::Map<Eigen::Vector3d> res(residuals);
    if (jacobians == nullptr || jacobians[0] == nullptr) {
      res = S_ * BatchSmoother::PriorResidual(mean_, x);
      return true;
    }
    Matrix3 J;
    res = S_ * BatchSmoother::PriorResidual(mean_, x, &J);
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J_out(jacobians[0]);
    J_out = S_ * J;
    return true;
  }

 private:
  Pose2 mean_;
  Matrix3 S_;
};

// Range-bearing of a landmark (second block: 2 parameters) or of another pose's position
// (second block: 3 parameters, the pose perturbed on the right).
template <int kTargetParams>
class RangeBearingCost final : public ceres::SizedCostFunction<2, 3, kTargetParams> {
 public:
  RangeBearingCost(const Eigen::Vector2d& z, const Matrix2& S) : z_(z), S_(S) {}
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const Pose2 x(parameters[0][0], parameters[0][1], parameters[0][2]);
    const Point2 p(parameters[1][0], parameters[1][1]);
    Eigen::Map<Eigen::Vector2d> res(residuals);
    if (jacobians == nullptr) {
      res = S_ * BatchSmoother::RangeBearingResidual(z_, x, p);
      return true;
    }
    Matrix23 J_x;
    Matrix2 J_p;
    res = S_ * BatchSmoother::RangeBearingResidual(z_, x, p, &J_x, &J_p);
    if (jacobians[0] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> J(jacobians[0]);
      J = S_ * J_x;
    }
    if (jacobians[1] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 2, kTargetParams, Eigen::RowMajor>> J(jacobians[1]);
      if constexpr (kTargetParams == 2) {
        J = S_ * J_p;
      } else {
        // The target's position moves by R(psi_b) (d_x, d_y) under its right perturbation.
        J.template leftCols<2>() = S_ * J_p * Rotation(parameters[1][2]);
        J.col(2).setZero();
      }
    }
    return true;
  }

 private:
  Eigen::Vector2d z_;
  Matrix2 S_;
};

}  // namespace

void SmootherOptions::validate() const {
  if (max_iterations < 1) throw std::invalid_argument("SmootherOptions.max_iterations must be >= 1");
  Require(NonNegative(function_tolerance), "SmootherOptions.function_tolerance must be >= 0");
  Require(NonNegative(gradient_tolerance), "SmootherOptions.gradient_tolerance must be >= 0");
  Require(NonNegative(parameter_tolerance), "SmootherOptions.parameter_tolerance must be >= 0");
  RequirePositive(max_solve_seconds, "SmootherOptions.max_solve_seconds");
  if (num_threads < 1) throw std::invalid_argument("SmootherOptions.num_threads must be >= 1");
}

Eigen::Vector2d BatchSmoother::RangeBearingResidual(const Eigen::Vector2d& z, const Pose2& x,
                                                    const Point2& p, Matrix23* J_r_x,
                                                    Matrix2* J_r_p) {
  Matrix23 J_coord;
  const Eigen::Vector2d h = RangeBearing(x, p, J_r_x != nullptr ? &J_coord : nullptr, J_r_p);
  if (J_r_x != nullptr) *J_r_x = J_coord * RightToCoordinates(x.z());
  return Eigen::Vector2d(h.x() - z.x(), WrapAngle(h.y() - z.y()));
}

Tangent2 BatchSmoother::PriorResidual(const Pose2& mean, const Pose2& x, Matrix3* J_r_x) {
  const Tangent2 r = Log(Between(mean, x));
  if (J_r_x != nullptr) *J_r_x = RightJacobianInverse2(r);
  return r;
}

std::size_t BatchSmoother::AddPose(const Pose2& initial) {
  if (!initial.allFinite()) throw std::invalid_argument("pose not finite");
  poses_.insert(poses_.end(), {initial.x(), initial.y(), WrapAngle(initial.z())});
  return num_poses() - 1;
}

std::size_t BatchSmoother::AddLandmark(const Point2& initial) {
  if (!initial.allFinite()) throw std::invalid_argument("landmark not finite");
  landmarks_.insert(landmarks_.end(), {initial.x(), initial.y()});
  return num_landmarks() - 1;
}

void BatchSmoother::CheckPose(std::size_t index) const {
  if (index >= num_poses()) {
    throw std::invalid_argument("unknown pose index " + std::to_string(index));
  }
}

Pose2 BatchSmoother::GetPose(std::size_t index) const {
  CheckPose(index);
  return Pose2(poses_[3 * index], poses_[3 * index + 1], poses_[3 * index + 2]);
}

Point2 BatchSmoother::GetLandmark(std::size_t index) const {
  if (index >= num_landmarks()) {
    throw std::invalid_argument("unknown landmark index " + std::to_string(index));
  }
  return Point2(landmarks_[2 * index], landmarks_[2 * index + 1]);
}

void BatchSmoother::SetPose(std::size_t index, const Pose2& pose) {
  CheckPose(index);
  if (!pose.allFinite()) throw std::invalid_argument("pose not finite");
  poses_[3 * index] = pose.x();
  poses_[3 * index + 1] = pose.y();
  poses_[3 * index + 2] = WrapAngle(pose.z());
}

void BatchSmoother::SetLandmark(std::size_t index, const Point2& point) {
  GetLandmark(index);
  if (!point.allFinite()) throw std::invalid_argument("landmark not finite");
  landmarks_[2 * index] = point.x();
  landmarks_[2 * index + 1] = point.y();
}

void BatchSmoother::AddPosePrior(std::size_t pose, const Pose2& mean,
                                 const Information3& information) {
  CheckPose(pose);
  if (!mean.allFinite()) throw std::invalid_argument("prior mean not finite");
  priors_.push_back({pose, Pose2(mean.x(), mean.y(), WrapAngle(mean.z())),
                     SqrtInformation<3>(information, "prior information")});
}

void BatchSmoother::AddOdometry(std::size_t from, std::size_t to, const Pose2& delta,
                                const Information3& information) {
  CheckPose(from);
  CheckPose(to);
  if (from == to) throw std::invalid_argument("odometry from a pose to itself");
  if (!delta.allFinite()) throw std::invalid_argument("odometry delta not finite");
  odometry_.push_back({from, to, Pose2(delta.x(), delta.y(), WrapAngle(delta.z())),
                       SqrtInformation<3>(information, "odometry information")});
}

namespace {
void CheckRangeBearing(const Eigen::Vector2d& z, const RobustLoss& loss) {
  if (!z.allFinite()) throw std::invalid_argument("range-bearing measurement not finite");
  RequirePositive(z.x(), "range");
  if (loss.kernel != RobustKernel::kNone) RequirePositive(loss.width, "RobustLoss.width");
}
}  // namespace

void BatchSmoother::AddLandmarkObservation(std::size_t pose, std::size_t landmark,
                                           const Eigen::Vector2d& z,
                                           const Information2& information,
                                           const RobustLoss& loss) {
  CheckPose(pose);
  GetLandmark(landmark);
  CheckRangeBearing(z, loss);
  const Information2 S = SqrtInformation<2>(information, "observation information");
  observations_.push_back({pose, landmark, false, z, S.transpose() * S, S, loss});
}

void BatchSmoother::AddPoseObservation(std::size_t observer, std::size_t target,
                                       const Eigen::Vector2d& z,
                                       const Information2& information,
                                       const RobustLoss& loss) {
  CheckPose(observer);
  CheckPose(target);
  if (observer == target) throw std::invalid_argument("a pose cannot sight itself");
  CheckRangeBearing(z, loss);
  const Information2 S = SqrtInformation<2>(information, "observation information");
  observations_.push_back({observer, target, true, z, S.transpose() * S, S, loss});
}

Eigen::VectorXd BatchSmoother::ObservationChi2() const {
  Eigen::VectorXd chi2(static_cast<Eigen::Index>(observations_.size()));
  for (std::size_t k = 0; k < observations_.size(); ++k) {
    const Observation& o = observations_[k];
    const Point2 p = o.of_pose ? GetPose(o.target).head<2>() : GetLandmark(o.target);
    const Eigen::Vector2d r = RangeBearingResidual(o.z, GetPose(o.observer), p);
    chi2(static_cast<Eigen::Index>(k)) = r.dot(o.information * r);
  }
  return chi2;
}

SmootherSummary BatchSmoother::Optimize(const SmootherOptions& options) {
  options.validate();
  const auto t0 = Clock::now();
  SmootherSummary summary;
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.enable_fast_removal = false;
  ceres::Problem problem(problem_options);
  RightPerturbationManifold<Se2Group> manifold;
  std::vector<char> pose_in_problem(num_poses(), 0);
  auto pose_block = [&](std::size_t i) {
    double* p = poses_.data() + 3 * i;
    if (pose_in_problem[i] == 0) {
      pose_in_problem[i] = 1;
      problem.AddParameterBlock(p, 3, &manifold);
    }
    return p;
  };
  for (const Prior& f : priors_) {
    problem.AddResidualBlock(new PriorCost(f.mean, f.sqrt_information), nullptr,
                             pose_block(f.pose));
  }
  for (const Odometry& f : odometry_) {
    problem.AddResidualBlock(new EdgeCost<Se2Group>(f.delta, f.sqrt_information), nullptr,
                             pose_block(f.from), pose_block(f.to));
  }
  for (const Observation& f : observations_) {
    double* observer = pose_block(f.observer);
    if (f.of_pose) {
      problem.AddResidualBlock(new RangeBearingCost<3>(f.z, f.sqrt_information),
                               MakeLoss(f.loss).release(), observer, pose_block(f.target));
    } else {
      problem.AddResidualBlock(new RangeBearingCost<2>(f.z, f.sqrt_information),
                               MakeLoss(f.loss).release(), observer,
                               landmarks_.data() + 2 * f.target);
    }
  }
  if (problem.NumResidualBlocks() == 0) {
    summary.termination = Termination::kNothingToSolve;
    summary.message = "no factors";
    return summary;
  }

  ceres::Solver::Options so;
  so.minimizer_type = ceres::TRUST_REGION;
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.sparse_linear_algebra_library_type =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ? ceres::SUITE_SPARSE
                                                                            : ceres::EIGEN_SPARSE;
  so.max_num_iterations = options.max_iterations;
  so.function_tolerance = options.function_tolerance;
  so.gradient_tolerance = options.gradient_tolerance;
  so.parameter_tolerance = options.parameter_tolerance;
  so.max_solver_time_in_seconds = options.max_solve_seconds;
  so.num_threads = options.num_threads;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary cs;
  internal::SolveWithThreads(so, options.num_threads, &problem, &cs);
  summary.initial_cost = cs.initial_cost;
  summary.final_cost = cs.final_cost;
  summary.iterations = cs.num_successful_steps + cs.num_unsuccessful_steps;
  summary.successful_iterations = cs.num_successful_steps;
  summary.message = cs.message;
  switch (cs.termination_type) {
    case ceres::CONVERGENCE:
      summary.termination = Termination::kConverged;
      break;
    case ceres::NO_CONVERGENCE:
      summary.termination = Termination::kMaxIterations;
      break;
    default:
      summary.termination = Termination::kFailure;
      break;
  }
  for (std::size_t i = 0; i < num_poses(); ++i) {
    poses_[3 * i + 2] = WrapAngle(poses_[3 * i + 2]);
  }
  summary.solve_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return summary;
}

}  // namespace cslam
