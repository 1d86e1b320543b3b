// Batch smoother on SE(2): the whole trajectory of one or several robots and the point
// landmarks they saw, in one nonlinear least-squares problem (docs/algorithms.md, "Batch
// smoother").
//
// Variables: poses X_i = (x, y, psi), perturbed on the right, X (+) d = X Exp(d) (the
// pose-graph solver's parametrization, GTSAM's retraction), and landmarks m_j in R^2.
// Factors, each a whitened residual S r with S^T S = Omega:
//   prior          r = Log(Z^-1 X_i)                     (3)  anchors the gauge
//   odometry       r = Log(Z^-1 X_i^-1 X_j)               (3)  the pose graph's edge error
//   landmark       r = h(X_i, m_j) - z                    (2)  range-bearing, bearing wrapped
//   robot sighting r = h(X_a, t(X_b)) - z                 (2)  range-bearing of another
//                                                              robot's position
// with h(X, p) = (|p - t|, atan2(p_y - y, p_x - x) - psi) (range_bearing.h). Range-bearing
// factors take a robust kernel on their whitened norm (RobustLoss of pose_graph.h).
// Objective: 0.5 sum rho(|S r|^2), GTSAM's graph error for the same factors and kernels.
// Levenberg-Marquardt on Ceres, analytic Jacobians, sparse normal Cholesky (CHOLMOD).
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <string>
#include <vector>

#include "cslam/pose_graph.h"
#include "cslam/se2.h"

namespace cslam {

struct SmootherOptions {
  int max_iterations = 100;                  // LM iterations (>= 1)
  double function_tolerance = 1e-9;          // stop when the relative cost decrease is below
  double gradient_tolerance = 1e-10;         // stop when max |gradient| (tangent space) is below
  double parameter_tolerance = 1e-9;         // stop when |step| / |x| is below
  double initial_trust_region_radius = 1e4;  // 1 / initial LM damping (Ceres' default)
  double max_solve_seconds = 1e6;            // wall-clock bound of one solve
  int num_threads = 1;                       // Jacobian evaluation and CHOLMOD threads
  // > 0: before the full solve, re-initialize the poses window by window in time order
  // (stamps of AddPose), each window's poses chained by odometry from the solved poses
  // before it, then solved with the landmarks and the previous window's poses held fixed.
  // LM from dead reckoning metres off converges slowly to a worse minimum; from this start
  // the full solve needs a few iterations. 0: start from the values as they are.
  double initialization_window_s = 0.0;
  int initialization_iterations = 10;  // LM iterations per window (>= 1)
  void validate() const;               // throws std::invalid_argument naming the bad field
};

struct SmootherSummary {
  double initial_cost = 0.0;  // 0.5 sum rho(|S r|^2) before
  double final_cost = 0.0;    // ... and after
  int iterations = 0;         // LM iterations, accepted and rejected
  int successful_iterations = 0;
  Termination termination = Termination::kConverged;
  std::string message;         // the solver's reason for stopping
  double solve_seconds = 0.0;  // wall time of Optimize, problem construction included
};

class BatchSmoother {
 public:
  using Information2 = Eigen::Matrix2d;
  using Information3 = Eigen::Matrix3d;

  // Variables; each returns its index. Throws on non-finite values.
  // stamp_s orders the poses for the windowed initialization (SmootherOptions).
  std::size_t AddPose(const Pose2& initial, double stamp_s = 0.0);
  std::size_t AddLandmark(const Point2& initial);

  // Factors; throw std::invalid_argument on an unknown index, a non-finite measurement, a
  // non-positive-definite information, a non-positive range, a bad loss width, or a
  // sighting of a pose by itself.
  void AddPosePrior(std::size_t pose, const Pose2& mean, const Information3& information);
  // delta: X_to in the frame of X_from (from the odometry between their times).
  void AddOdometry(std::size_t from, std::size_t to, const Pose2& delta,
                   const Information3& information);
  // z = (range_m, bearing_rad) of the landmark from the pose.
  void AddLandmarkObservation(std::size_t pose, std::size_t landmark, const Eigen::Vector2d& z,
                              const Information2& information, const RobustLoss& loss);
  // z = (range_m, bearing_rad) of the target pose's position from the observer pose.
  void AddPoseObservation(std::size_t observer, std::size_t target, const Eigen::Vector2d& z,
                          const Information2& information, const RobustLoss& loss);

  std::size_t num_poses() const { return poses_.size() / 3; }
  std::size_t num_landmarks() const { return landmarks_.size() / 2; }
  std::size_t num_observations() const { return observations_.size(); }
  Pose2 GetPose(std::size_t index) const;
  Point2 GetLandmark(std::size_t index) const;
  void SetPose(std::size_t index, const Pose2& pose);
  void SetLandmark(std::size_t index, const Point2& point);

  // Levenberg-Marquardt over every pose and landmark, warm-started from their current values.
  // Variables no factor touches keep their values.
  SmootherSummary Optimize(const SmootherOptions& options);

  // r^T Omega r of every range-bearing factor (landmarks and sightings, in the order added),
  // without the kernel: which measurements the solution disagrees with.
  Eigen::VectorXd ObservationChi2() const;

  // r = h(X, p) - z, bearing wrapped, and its Jacobians for the right perturbation of X and
  // for p itself (what the optimizer uses; either pointer may be null).
  static Eigen::Vector2d RangeBearingResidual(const Eigen::Vector2d& z, const Pose2& x,
                                              const Point2& p, Matrix23* J_r_x = nullptr,
                                              Matrix2* J_r_p = nullptr);
  // r = Log(Z^-1 X) and its Jacobian for the right perturbation of X.
  static Tangent2 PriorResidual(const Pose2& mean, const Pose2& x, Matrix3* J_r_x = nullptr);

 private:
  friend struct SmootherProblemBuilder;  // batch_smoother.cc: builds Ceres problems
  void InitializeInWindows(const SmootherOptions& options);

  struct Prior {
    std::size_t pose;
    Pose2 mean;
    Information3 sqrt_information;
  };
  struct Odometry {
    std::size_t from, to;
    Pose2 delta;
    Information3 sqrt_information;
  };
  struct Observation {
    std::size_t observer;
    std::size_t target;  // a landmark index, or a pose index when of_pose
    bool of_pose;
    Eigen::Vector2d z;
    Information2 information;
    Information2 sqrt_information;
    RobustLoss loss;
  };
  void CheckPose(std::size_t index) const;

  std::vector<double> poses_;      // (x, y, psi) per pose
  std::vector<double> stamps_;     // per pose
  std::vector<double> landmarks_;  // (x, y) per landmark
  std::vector<Prior> priors_;
  std::vector<Odometry> odometry_;
  std::vector<Observation> observations_;
};

}  // namespace cslam
