#include "cslam/batch_smoother.h"

#include <ceres/ceres.h>

#include <Eigen/Cholesky>
#include <algorithm>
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
using internal::SetStoppingOptions;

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
  if (max_iterations < 1)
    throw std::invalid_argument("SmootherOptions.max_iterations must be >= 1");
  Require(NonNegative(function_tolerance), "SmootherOptions.function_tolerance must be >= 0");
  Require(NonNegative(gradient_tolerance), "SmootherOptions.gradient_tolerance must be >= 0");
  Require(NonNegative(parameter_tolerance), "SmootherOptions.parameter_tolerance must be >= 0");
  RequirePositive(max_solve_seconds, "SmootherOptions.max_solve_seconds");
  RequirePositive(initial_trust_region_radius, "SmootherOptions.initial_trust_region_radius");
  if (num_threads < 1) throw std::invalid_argument("SmootherOptions.num_threads must be >= 1");
  Require(NonNegative(initialization_window_s),
          "SmootherOptions.initialization_window_s must be finite and >= 0");
  if (initialization_iterations < 1) {
    throw std::invalid_argument("SmootherOptions.initialization_iterations must be >= 1");
  }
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

std::size_t BatchSmoother::AddPose(const Pose2& initial, double stamp_s) {
  if (!initial.allFinite()) throw std::invalid_argument("pose not finite");
  if (!std::isfinite(stamp_s)) throw std::invalid_argument("pose stamp not finite");
  stamps_.push_back(stamp_s);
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
                                       const Eigen::Vector2d& z, const Information2& information,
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

// Builds the Ceres problem of the factors whose poses all have a role: kVariable poses are
// optimized, kConstant ones held; with no roles every pose is variable. Landmarks observed
// by an included factor are variables.
struct SmootherProblemBuilder {
  enum Role : char { kOut = 0, kConstant = 1, kVariable = 2 };

  static void Build(BatchSmoother& s, const std::vector<char>* role, ceres::Problem* problem,
                    ceres::Manifold* manifold, std::vector<char>* pose_in_problem,
                    std::vector<char>* landmark_in_problem) {
    pose_in_problem->assign(s.num_poses(), 0);
    landmark_in_problem->assign(s.num_landmarks(), 0);
    auto usable = [&](std::size_t i) { return role == nullptr || (*role)[i] != kOut; };
    auto pose_block = [&](std::size_t i) {
      double* p = s.poses_.data() + 3 * i;
      if ((*pose_in_problem)[i] == 0) {
        (*pose_in_problem)[i] = 1;
        problem->AddParameterBlock(p, 3, manifold);
        if (role != nullptr && (*role)[i] == kConstant) problem->SetParameterBlockConstant(p);
      }
      return p;
    };
    auto any_variable = [&](std::size_t a, std::size_t b) {
      return role == nullptr || (*role)[a] == kVariable || (*role)[b] == kVariable;
    };
    for (const auto& f : s.priors_) {
      if (!usable(f.pose) || !any_variable(f.pose, f.pose)) continue;
      problem->AddResidualBlock(new PriorCost(f.mean, f.sqrt_information), nullptr,
                                pose_block(f.pose));
    }
    for (const auto& f : s.odometry_) {
      if (!usable(f.from) || !usable(f.to) || !any_variable(f.from, f.to)) continue;
      problem->AddResidualBlock(new EdgeCost<Se2Group>(f.delta, f.sqrt_information), nullptr,
                                pose_block(f.from), pose_block(f.to));
    }
    for (const auto& f : s.observations_) {
      if (!usable(f.observer)) continue;
      if (f.of_pose) {
        if (!usable(f.target) || !any_variable(f.observer, f.target)) continue;
        problem->AddResidualBlock(new RangeBearingCost<3>(f.z, f.sqrt_information),
                                  MakeLoss(f.loss).release(), pose_block(f.observer),
                                  pose_block(f.target));
      } else {
        (*landmark_in_problem)[f.target] = 1;
        problem->AddResidualBlock(new RangeBearingCost<2>(f.z, f.sqrt_information),
                                  MakeLoss(f.loss).release(), pose_block(f.observer),
                                  s.landmarks_.data() + 2 * f.target);
      }
    }
  }

  static ceres::Solver::Options SolverOptions(BatchSmoother& s, const SmootherOptions& options,
                                              const std::vector<char>& pose_in_problem,
                                              const std::vector<char>& landmark_in_problem) {
    ceres::Solver::Options so;
    so.minimizer_type = ceres::TRUST_REGION;
    so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
    so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    so.sparse_linear_algebra_library_type =
        ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ? ceres::SUITE_SPARSE
                                                                              : ceres::EIGEN_SPARSE;
    SetStoppingOptions(options, &so);
    // Landmarks last: each is seen from thousands of poses, so eliminating one early would
    // fill the factor between all of them; after the (banded) trajectories it only adds a
    // dense border of two columns per landmark. Within the groups Ceres' AMD orders.
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (std::size_t i = 0; i < pose_in_problem.size(); ++i) {
      if (pose_in_problem[i] != 0) ordering->AddElementToGroup(s.poses_.data() + 3 * i, 0);
    }
    for (std::size_t j = 0; j < landmark_in_problem.size(); ++j) {
      if (landmark_in_problem[j] != 0) ordering->AddElementToGroup(s.landmarks_.data() + 2 * j, 1);
    }
    so.linear_solver_ordering = ordering;
    so.logging_type = ceres::SILENT;
    so.minimizer_progress_to_stdout = false;
    return so;
  }
};

void BatchSmoother::InitializeInWindows(const SmootherOptions& options) {
  using Builder = SmootherProblemBuilder;
  const std::size_t n = num_poses();
  std::vector<std::size_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return stamps_[a] < stamps_[b]; });
  // Odometry into each pose (the chain that carries a solved pose forward).
  std::vector<std::vector<std::size_t>> odometry_into(n);
  for (std::size_t k = 0; k < odometry_.size(); ++k) odometry_into[odometry_[k].to].push_back(k);
  std::vector<std::vector<std::size_t>> priors_of(n);
  for (std::size_t k = 0; k < priors_.size(); ++k) priors_of[priors_[k].pose].push_back(k);
  std::vector<std::vector<std::size_t>> observed_by(n);
  for (std::size_t k = 0; k < observations_.size(); ++k) {
    if (!observations_[k].of_pose) observed_by[observations_[k].observer].push_back(k);
  }
  std::vector<char> landmark_set(num_landmarks(), 0);
  std::vector<char> role(n, Builder::kOut);
  std::vector<char> placed(n, 0);
  SmootherOptions window_options = options;
  window_options.max_iterations = options.initialization_iterations;
  window_options.function_tolerance = std::max(options.function_tolerance, 1e-4);
  RightPerturbationManifold<Se2Group> manifold;
  std::size_t begin = 0;
  std::vector<std::size_t> previous;
  while (begin < n) {
    const double end_stamp = stamps_[order[begin]] + options.initialization_window_s;
    std::size_t end = begin;
    while (end < n && stamps_[order[end]] < end_stamp) ++end;
    // Chain the window's poses from what is placed before them, in time order; a pose with
    // none (a robot's first) starts at its prior's mean when it has one.
    for (std::size_t k = begin; k < end; ++k) {
      const std::size_t i = order[k];
      for (std::size_t f : odometry_into[i]) {
        const Odometry& o = odometry_[f];
        if (placed[o.from] == 0) continue;
        SetPose(i, Compose(GetPose(o.from), o.delta));
        placed[i] = 1;
        break;
      }
      if (placed[i] == 0 && !priors_of[i].empty()) SetPose(i, priors_[priors_of[i][0]].mean);
      placed[i] = 1;
      for (std::size_t f : observed_by[i]) {
        const Observation& o = observations_[f];
        if (landmark_set[o.target] != 0) continue;
        SetLandmark(o.target, InverseRangeBearing(GetPose(i), o.z));
        landmark_set[o.target] = 1;
      }
    }
    for (std::size_t i : previous) role[i] = Builder::kConstant;
    for (std::size_t k = begin; k < end; ++k) role[order[k]] = Builder::kVariable;
    {
      ceres::Problem::Options problem_options;
      problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
      problem_options.enable_fast_removal = false;
      ceres::Problem problem(problem_options);
      std::vector<char> pose_in, landmark_in;
      Builder::Build(*this, &role, &problem, &manifold, &pose_in, &landmark_in);
      if (problem.NumResidualBlocks() > 0) {
        ceres::Solver::Summary cs;
        internal::SolveWithThreads(
            Builder::SolverOptions(*this, window_options, pose_in, landmark_in),
            options.num_threads, &problem, &cs);
      }
    }
    for (std::size_t i : previous) role[i] = Builder::kOut;
    previous.assign(order.begin() + static_cast<std::ptrdiff_t>(begin),
                    order.begin() + static_cast<std::ptrdiff_t>(end));
    begin = end;
  }
}

SmootherSummary BatchSmoother::Optimize(const SmootherOptions& options) {
  options.validate();
  const auto t0 = Clock::now();
  SmootherSummary summary;
  if (options.initialization_window_s > 0.0 && num_poses() > 0) InitializeInWindows(options);
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.enable_fast_removal = false;
  ceres::Problem problem(problem_options);
  RightPerturbationManifold<Se2Group> manifold;
  std::vector<char> pose_in_problem, landmark_in_problem;
  SmootherProblemBuilder::Build(*this, nullptr, &problem, &manifold, &pose_in_problem,
                                &landmark_in_problem);
  if (problem.NumResidualBlocks() == 0) {
    summary.termination = Termination::kNothingToSolve;
    summary.message = "no factors";
    return summary;
  }
  const ceres::Solver::Options so =
      SmootherProblemBuilder::SolverOptions(*this, options, pose_in_problem, landmark_in_problem);
  ceres::Solver::Summary cs;
  internal::SolveWithThreads(so, options.num_threads, &problem, &cs);
  internal::SetOutcome(cs, &summary);
  for (std::size_t i = 0; i < num_poses(); ++i) {
    poses_[3 * i + 2] = WrapAngle(poses_[3 * i + 2]);
  }
  summary.solve_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return summary;
}

}  // namespace cslam
