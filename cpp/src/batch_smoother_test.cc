// Batch smoother: residual Jacobians against central finite differences of the right
// perturbation, small problems with a known optimum (one robot, two robots joined only by
// sightings), the robust kernel against a gross outlier, and input errors.
#include "cslam/batch_smoother.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "cslam/range_bearing.h"
#include "testing/jacobian_check.h"

namespace cslam {
namespace {

using testing::NumericJacobian;

Pose2 Perturbed(const Pose2& x, const Eigen::VectorXd& d) {
  return Compose(x, Exp(Tangent2(d(0), d(1), d(2))));
}

TEST(BatchSmoother, RangeBearingJacobiansMatchFiniteDifferences) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  for (int trial = 0; trial < 50; ++trial) {
    const Pose2 x(u(rng), u(rng), u(rng));
    const Point2 p(u(rng) + 4.0, u(rng));
    const Eigen::Vector2d z(2.0, 0.3 * u(rng));
    Matrix23 J_x;
    Matrix2 J_p;
    BatchSmoother::RangeBearingResidual(z, x, p, &J_x, &J_p);
    const Eigen::MatrixXd nx = NumericJacobian(
        [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
          return BatchSmoother::RangeBearingResidual(z, Perturbed(x, d), p);
        },
        Eigen::VectorXd::Zero(3), {1});
    const Eigen::MatrixXd np = NumericJacobian(
        [&](const Eigen::VectorXd& q) -> Eigen::VectorXd {
          return BatchSmoother::RangeBearingResidual(z, x, Point2(q(0), q(1)));
        },
        Eigen::VectorXd(p), {1});
    EXPECT_LT((J_x - nx).cwiseAbs().maxCoeff(), 1e-7) << trial;
    EXPECT_LT((J_p - np).cwiseAbs().maxCoeff(), 1e-7) << trial;
  }
}

TEST(BatchSmoother, BearingResidualIsWrapped) {
  // True bearing just below +pi, measured just above -pi: a small residual, not 2 pi.
  const Pose2 x(0.0, 0.0, 0.0);
  const Point2 p(-1.0, 1e-3);
  const Eigen::Vector2d z(1.0, -M_PI + 1e-3);
  const Eigen::Vector2d r = BatchSmoother::RangeBearingResidual(z, x, p);
  EXPECT_LT(std::abs(r.y()), 3e-3);
}

TEST(BatchSmoother, PriorJacobianMatchesFiniteDifferences) {
  const Pose2 mean(1.0, -2.0, 2.9);
  const Pose2 x(1.3, -1.7, -3.0);
  Matrix3 J;
  BatchSmoother::PriorResidual(mean, x, &J);
  const Eigen::MatrixXd n = NumericJacobian(
      [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
        return BatchSmoother::PriorResidual(mean, Perturbed(x, d));
      },
      Eigen::VectorXd::Zero(3), {2});
  EXPECT_LT((J - n).cwiseAbs().maxCoeff(), 1e-7);
}

// A robot driving a square-ish loop past three landmarks, with exact measurements.
struct Scene {
  std::vector<Pose2> poses;
  std::vector<Point2> landmarks;
};

Scene MakeScene() {
  Scene s;
  Pose2 x(0.0, 0.0, 0.0);
  for (int k = 0; k < 12; ++k) {
    s.poses.push_back(x);
    x = Compose(x, Pose2(0.8, 0.0, k % 3 == 2 ? M_PI / 2 : 0.1));
  }
  s.landmarks = {Point2(1.5, 1.0), Point2(-0.5, 2.0), Point2(1.0, -1.5)};
  return s;
}

const Eigen::Matrix3d kOdometryInfo = Eigen::Vector3d(400.0, 2500.0, 900.0).asDiagonal();
const Eigen::Matrix2d kObsInfo = Eigen::Vector2d(1.0 / 0.04, 1.0 / 1e-4).asDiagonal();

void AddChain(BatchSmoother* s, const std::vector<Pose2>& truth, std::size_t first) {
  for (std::size_t k = 0; k + 1 < truth.size(); ++k) {
    s->AddOdometry(first + k, first + k + 1, Between(truth[k], truth[k + 1]), kOdometryInfo);
  }
}

TEST(BatchSmoother, RecoversKnownSolutionFromPerturbedStart) {
  const Scene scene = MakeScene();
  BatchSmoother s;
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 0.3);
  for (const Pose2& p : scene.poses) s.AddPose(p + Pose2(n(rng), n(rng), 0.5 * n(rng)));
  for (const Point2& m : scene.landmarks) s.AddLandmark(m + Point2(n(rng), n(rng)));
  s.AddPosePrior(0, scene.poses[0], Eigen::Matrix3d::Identity() * 1e6);
  AddChain(&s, scene.poses, 0);
  const RobustLoss huber{RobustKernel::kHuber, 1.345};
  for (std::size_t k = 0; k < scene.poses.size(); ++k) {
    for (std::size_t j = 0; j < scene.landmarks.size(); ++j) {
      s.AddLandmarkObservation(k, j, RangeBearing(scene.poses[k], scene.landmarks[j]), kObsInfo,
                               huber);
    }
  }
  const SmootherSummary summary = s.Optimize({});
  EXPECT_EQ(summary.termination, Termination::kConverged) << summary.message;
  EXPECT_LT(summary.final_cost, 1e-12);
  EXPECT_GT(summary.initial_cost, 1.0);
  for (std::size_t k = 0; k < scene.poses.size(); ++k) {
    EXPECT_LT(Log(Between(scene.poses[k], s.GetPose(k))).norm(), 1e-6) << k;
  }
  for (std::size_t j = 0; j < scene.landmarks.size(); ++j) {
    EXPECT_LT((s.GetLandmark(j) - scene.landmarks[j]).norm(), 1e-6) << j;
  }
  EXPECT_LT(s.ObservationChi2().maxCoeff(), 1e-10);
}

TEST(BatchSmoother, SightingsPlaceARobotWithoutPrior) {
  // Robot B has no prior and sees no landmark: only A's sightings of it fix its trajectory.
  const Scene scene = MakeScene();
  std::vector<Pose2> b;
  for (const Pose2& p : scene.poses) b.push_back(Compose(Pose2(0.5, 3.0, -0.4), p));
  BatchSmoother s;
  for (const Pose2& p : scene.poses) s.AddPose(p + Pose2(0.1, -0.1, 0.05));
  const std::size_t b0 = s.num_poses();
  for (const Pose2& p : b) s.AddPose(p + Pose2(-0.4, 0.3, 0.2));
  s.AddPosePrior(0, scene.poses[0], Eigen::Matrix3d::Identity() * 1e6);
  AddChain(&s, scene.poses, 0);
  AddChain(&s, b, b0);
  for (std::size_t k : {0u, 4u, 8u, 11u}) {
    s.AddPoseObservation(k, b0 + k, RangeBearing(scene.poses[k], b[k].head<2>()), kObsInfo, {});
  }
  const SmootherSummary summary = s.Optimize({});
  EXPECT_EQ(summary.termination, Termination::kConverged) << summary.message;
  EXPECT_LT(summary.final_cost, 1e-12);
  for (std::size_t k = 0; k < b.size(); ++k) {
    EXPECT_LT(Log(Between(b[k], s.GetPose(b0 + k))).norm(), 1e-6) << k;
  }
}

TEST(BatchSmoother, HuberBoundsTheEffectOfAGrossOutlier) {
  const Scene scene = MakeScene();
  auto solve = [&](const RobustLoss& loss) {
    BatchSmoother s;
    for (const Pose2& p : scene.poses) s.AddPose(p);
    for (const Point2& m : scene.landmarks) s.AddLandmark(m);
    s.AddPosePrior(0, scene.poses[0], Eigen::Matrix3d::Identity() * 1e6);
    AddChain(&s, scene.poses, 0);
    for (std::size_t k = 0; k < scene.poses.size(); ++k) {
      Eigen::Vector2d z = RangeBearing(scene.poses[k], scene.landmarks[0]);
      if (k == 6) z.y() += 0.3;  // a wrong bearing, 30 sigma off
      s.AddLandmarkObservation(k, 0, z, kObsInfo, loss);
    }
    s.Optimize({});
    double worst = (s.GetLandmark(0) - scene.landmarks[0]).norm();
    for (std::size_t k = 0; k < scene.poses.size(); ++k) {
      worst = std::max(worst, Log(Between(scene.poses[k], s.GetPose(k))).norm());
    }
    return worst;
  };
  const double plain = solve({});
  const double huber = solve({RobustKernel::kHuber, 1.345});
  // Measured: 0.28 plain, 0.14 under Huber (its influence is bounded, not removed).
  EXPECT_GT(plain, 0.05);
  EXPECT_LT(huber, 0.6 * plain);
}

TEST(BatchSmoother, RejectsBadInput) {
  BatchSmoother s;
  EXPECT_THROW(s.AddPose(Pose2(NAN, 0.0, 0.0)), std::invalid_argument);
  s.AddPose(Pose2::Zero());
  s.AddPose(Pose2::Zero());
  s.AddLandmark(Point2(1.0, 0.0));
  EXPECT_THROW(s.AddOdometry(0, 2, Pose2::Zero(), kOdometryInfo), std::invalid_argument);
  EXPECT_THROW(s.AddOdometry(0, 0, Pose2::Zero(), kOdometryInfo), std::invalid_argument);
  EXPECT_THROW(s.AddOdometry(0, 1, Pose2::Zero(), -kOdometryInfo), std::invalid_argument);
  EXPECT_THROW(s.AddLandmarkObservation(0, 1, Eigen::Vector2d(1.0, 0.0), kObsInfo, {}),
               std::invalid_argument);
  EXPECT_THROW(s.AddLandmarkObservation(0, 0, Eigen::Vector2d(-1.0, 0.0), kObsInfo, {}),
               std::invalid_argument);
  EXPECT_THROW(s.AddPoseObservation(1, 1, Eigen::Vector2d(1.0, 0.0), kObsInfo, {}),
               std::invalid_argument);
  EXPECT_THROW(s.AddLandmarkObservation(0, 0, Eigen::Vector2d(1.0, 0.0), kObsInfo,
                                        {RobustKernel::kHuber, 0.0}),
               std::invalid_argument);
  SmootherOptions bad;
  bad.max_iterations = 0;
  EXPECT_THROW(s.Optimize(bad), std::invalid_argument);
  EXPECT_EQ(s.Optimize({}).termination, Termination::kNothingToSolve);
}

}  // namespace
}  // namespace cslam
