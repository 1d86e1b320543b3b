// Every model Jacobian of range_bearing.h against central finite differences.
#include "cslam/range_bearing.h"

#include <gtest/gtest.h>

#include <cmath>

#include "testing/jacobian_check.h"

namespace cslam {
namespace {

using testing::NumericJacobian;

struct PosePoint {
  Pose2 pose;
  Point2 m;
};

const PosePoint kCases[] = {
    {{0.0, 0.0, 0.0}, {3.0, 1.0}},
    {{1.0, -2.0, 3.1}, {-4.0, -2.5}},  // heading near pi, bearing near the wrap
    {{-5.0, 2.0, -1.2}, {-5.5, 8.0}},
    {{10.0, 10.0, 0.7}, {9.0, 10.1}},
};

TEST(RangeBearing, JacobiansMatchFiniteDifferences) {
  for (const PosePoint& c : kCases) {
    Matrix23 J_pose;
    Matrix22 J_m;
    RangeBearing(c.pose, c.m, &J_pose, &J_m);
    const Eigen::MatrixXd N_pose = NumericJacobian(
        [&](const Eigen::VectorXd& p) -> Eigen::VectorXd { return RangeBearing(Pose2(p), c.m); },
        c.pose, {1});
    const Eigen::MatrixXd N_m = NumericJacobian(
        [&](const Eigen::VectorXd& m) -> Eigen::VectorXd {
          return RangeBearing(c.pose, Point2(m));
        },
        c.m, {1});
    EXPECT_LT((J_pose - N_pose).cwiseAbs().maxCoeff(), 1e-7);
    EXPECT_LT((J_m - N_m).cwiseAbs().maxCoeff(), 1e-7);
  }
}

TEST(RangeBearing, HandValues) {
  // A point 3 m ahead and 4 m to port of a vehicle heading north: range 5, bearing atan2(4, 3).
  const Vector2 z = RangeBearing(Pose2(1.0, 1.0, M_PI / 2), Point2(-3.0, 4.0));
  EXPECT_NEAR(z(0), 5.0, 1e-12);
  EXPECT_NEAR(z(1), std::atan2(4.0, 3.0), 1e-12);
}

TEST(InverseRangeBearing, InvertsTheModelAndJacobiansMatch) {
  for (const PosePoint& c : kCases) {
    const Vector2 z = RangeBearing(c.pose, c.m);
    Matrix23 J_pose;
    Matrix22 J_z;
    const Point2 m = InverseRangeBearing(c.pose, z, &J_pose, &J_z);
    EXPECT_LT((m - c.m).norm(), 1e-12);
    const Eigen::MatrixXd N_pose = NumericJacobian(
        [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
          return InverseRangeBearing(Pose2(p), z);
        },
        c.pose);
    const Eigen::MatrixXd N_z = NumericJacobian(
        [&](const Eigen::VectorXd& zz) -> Eigen::VectorXd {
          return InverseRangeBearing(c.pose, Vector2(zz));
        },
        z);
    EXPECT_LT((J_pose - N_pose).cwiseAbs().maxCoeff(), 1e-7);
    EXPECT_LT((J_z - N_z).cwiseAbs().maxCoeff(), 1e-7);
  }
}

TEST(PredictPose, JacobiansMatchFiniteDifferences) {
  const MotionInput inputs[] = {
      {1.5, 0.2, 0.3, 1.0, 1.0},
      {-0.4, 0.7, -1.1, 0.93, 1.04},
      {2.0, 0.0, 0.0, 1.1, 0.9},
  };
  const Pose2 poses[] = {{0.0, 0.0, 0.0}, {3.0, -1.0, 3.0}, {-2.0, 5.0, -2.4}};
  for (const MotionInput& in : inputs) {
    for (const Pose2& pose : poses) {
      for (double dt : {0.01, 0.5}) {
        Matrix3 J_pose, J_in;
        Eigen::Matrix<double, 3, 2> J_scale;
        PredictPose(pose, in, dt, &J_pose, &J_in, &J_scale);
        const Eigen::MatrixXd N_pose = NumericJacobian(
            [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
              return PredictPose(Pose2(p), in, dt);
            },
            pose, {2});
        const Eigen::MatrixXd N_in = NumericJacobian(
            [&](const Eigen::VectorXd& u) -> Eigen::VectorXd {
              MotionInput q = in;
              q.u_mps = u(0);
              q.v_mps = u(1);
              q.r_radps = u(2);
              return PredictPose(pose, q, dt);
            },
            Eigen::Vector3d(in.u_mps, in.v_mps, in.r_radps), {2});
        const Eigen::MatrixXd N_scale = NumericJacobian(
            [&](const Eigen::VectorXd& s) -> Eigen::VectorXd {
              MotionInput q = in;
              q.scale_uv = s(0);
              q.scale_r = s(1);
              return PredictPose(pose, q, dt);
            },
            Eigen::Vector2d(in.scale_uv, in.scale_r), {2});
        EXPECT_LT((J_pose - N_pose).cwiseAbs().maxCoeff(), 1e-8);
        EXPECT_LT((J_in - N_in).cwiseAbs().maxCoeff(), 1e-8);
        EXPECT_LT((J_scale - N_scale).cwiseAbs().maxCoeff(), 1e-8);
      }
    }
  }
}

TEST(PredictPose, StraightLineAndPureRotationHandValues) {
  const Pose2 a = PredictPose(Pose2(1.0, 2.0, M_PI / 2), {2.0, 0.0, 0.0, 1.0, 1.0}, 0.5);
  EXPECT_LT((a - Pose2(1.0, 3.0, M_PI / 2)).norm(), 1e-12);
  const Pose2 b = PredictPose(Pose2(0.0, 0.0, 3.0), {0.0, 0.0, 1.0, 1.0, 1.0}, 0.5);
  EXPECT_NEAR(b(2), 3.5 - 2 * M_PI, 1e-12);
  // The midpoint rule is exact in heading and second-order in position: a quarter circle of
  // radius 1 in 100 steps lands within 1e-4 m of (1, 1).
  Pose2 p(0.0, 0.0, 0.0);
  for (int k = 0; k < 100; ++k) p = PredictPose(p, {1.0, 0.0, 1.0, 1.0, 1.0}, M_PI / 200);
  EXPECT_LT((p.head<2>() - Eigen::Vector2d(1.0, 1.0)).norm(), 1e-4);
}

TEST(GpsPosition, LeverArmAndJacobian) {
  const Point2 a(0.5, -0.2);
  const Pose2 pose(3.0, 4.0, 2.0);
  Matrix23 J;
  const Point2 g = GpsPosition(pose, a, &J);
  EXPECT_LT((g - TransformPoint(pose, a)).norm(), 1e-12);
  const Eigen::MatrixXd N = NumericJacobian(
      [&](const Eigen::VectorXd& p) -> Eigen::VectorXd { return GpsPosition(Pose2(p), a); }, pose);
  EXPECT_LT((J - N).cwiseAbs().maxCoeff(), 1e-8);
}

}  // namespace
}  // namespace cslam
