#include "cslam/se2.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "testing/jacobian_check.h"

namespace cslam {
namespace {

using Eigen::VectorXd;
using testing::NumericJacobian;

constexpr double kPi = 3.14159265358979323846;
constexpr double kJacobianTol = 1e-7;

// Poses that cover the awkward places: identity, near +-pi, tiny and large rotations.
std::vector<Pose2> SamplePoses() {
  std::vector<Pose2> poses = {Pose2(0, 0, 0),        Pose2(1.5, -2.0, 0.3),
                              Pose2(-3.0, 4.0, 3.1), Pose2(10.0, 0.1, -3.1),
                              Pose2(0.2, 0.3, 1e-7), Pose2(-7.0, -1.0, -1.9)};
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> pos(-20.0, 20.0);
  std::uniform_real_distribution<double> ang(-3.0, 3.0);
  for (int i = 0; i < 20; ++i) poses.emplace_back(pos(rng), pos(rng), ang(rng));
  return poses;
}

TEST(WrapAngle, MapsIntoHalfOpenInterval) {
  EXPECT_DOUBLE_EQ(WrapAngle(kPi), kPi);
  EXPECT_DOUBLE_EQ(WrapAngle(-kPi), kPi);
  EXPECT_NEAR(WrapAngle(3 * kPi), kPi, 1e-12);
  EXPECT_NEAR(WrapAngle(-3 * kPi + 0.1), -kPi + 0.1, 1e-12);
  EXPECT_NEAR(WrapAngle(2 * kPi + 0.25), 0.25, 1e-12);
  EXPECT_DOUBLE_EQ(WrapAngle(0.5), 0.5);
  for (double a = -50.0; a < 50.0; a += 0.37) {
    const double w = WrapAngle(a);
    EXPECT_GT(w, -kPi);
    EXPECT_LE(w, kPi);
    EXPECT_NEAR(std::remainder(a - w, 2 * kPi), 0.0, 1e-9);
  }
}

TEST(Compose, HandComputedValue) {
  // a = (1, 2, 90 deg), b = (3, 0, 90 deg): b's x axis is a's y axis, so t = (1, 5).
  const Pose2 out = Compose(Pose2(1, 2, kPi / 2), Pose2(3, 0, kPi / 2));
  EXPECT_NEAR(out.x(), 1.0, 1e-12);
  EXPECT_NEAR(out.y(), 5.0, 1e-12);
  EXPECT_NEAR(out.z(), kPi, 1e-12);
}

TEST(Compose, InverseIsIdentity) {
  for (const Pose2& a : SamplePoses()) {
    const Pose2 e = Compose(a, Inverse(a));
    EXPECT_NEAR(e.norm(), 0.0, 1e-12);
    const Pose2 e2 = Compose(Inverse(a), a);
    EXPECT_NEAR(e2.norm(), 0.0, 1e-12);
  }
}

TEST(Compose, JacobiansMatchFiniteDifferences) {
  const auto poses = SamplePoses();
  for (size_t i = 0; i + 1 < poses.size(); ++i) {
    const Pose2 a = poses[i];
    const Pose2 b = poses[i + 1];
    Matrix3 J_a, J_b;
    Compose(a, b, &J_a, &J_b);
    const auto f_a = [&](const VectorXd& x) -> VectorXd { return Compose(x, b); };
    const auto f_b = [&](const VectorXd& x) -> VectorXd { return Compose(a, x); };
    EXPECT_LT((J_a - NumericJacobian(f_a, a, {2})).norm(), kJacobianTol) << "pose " << i;
    EXPECT_LT((J_b - NumericJacobian(f_b, b, {2})).norm(), kJacobianTol) << "pose " << i;
  }
}

TEST(Compose, CovarianceOfIndependentPosesIsFirstOrderPropagation) {
  // Hand-derived: a = (1, 2, pi/2) with P_a = diag(0.01, 0.04, 0.0025); b = (3, 0, 0) with
  // P_b = diag(0.09, 0.01, 0). Then J_a = [1 0 -s*3-c*0; 0 1 c*3-s*0; 0 0 1] = [1 0 -3;
  // 0 1 0; 0 0 1] and J_b = R(pi/2) (+) 1: x-variance 0.01 + 9 * 0.0025 + 0.01 (b's y
  // turned into x), y-variance 0.04 + 0.09, xy 0, x-psi -3 * 0.0025.
  const Pose2 a(1.0, 2.0, kPi / 2);
  const Pose2 b(3.0, 0.0, 0.0);
  const Matrix3 P_a = Eigen::Vector3d(0.01, 0.04, 0.0025).asDiagonal();
  const Matrix3 P_b = Eigen::Vector3d(0.09, 0.01, 0.0).asDiagonal();
  Matrix3 P;
  const Pose2 out = ComposeWithCovariance(a, P_a, b, P_b, &P);
  EXPECT_NEAR((out - Pose2(1.0, 5.0, kPi / 2)).norm(), 0.0, 1e-12);
  Matrix3 expected;
  expected << 0.01 + 9 * 0.0025 + 0.01, 0.0, -3 * 0.0025,  //
      0.0, 0.04 + 0.09, 0.0,                               //
      -3 * 0.0025, 0.0, 0.0025;
  EXPECT_LT((P - expected).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(P, P.transpose());
}

TEST(Inverse, JacobianMatchesFiniteDifferences) {
  for (const Pose2& a : SamplePoses()) {
    Matrix3 J;
    Inverse(a, &J);
    const auto f = [&](const VectorXd& x) -> VectorXd { return Inverse(x); };
    EXPECT_LT((J - NumericJacobian(f, a, {2})).norm(), kJacobianTol);
  }
}

TEST(Between, EqualsInverseComposeAndJacobiansMatch) {
  const auto poses = SamplePoses();
  for (size_t i = 0; i + 1 < poses.size(); ++i) {
    const Pose2 a = poses[i];
    const Pose2 b = poses[i + 1];
    Matrix3 J_a, J_b;
    const Pose2 d = Between(a, b, &J_a, &J_b);
    const Pose2 ref = Compose(Inverse(a), b);
    EXPECT_LT((d.head<2>() - ref.head<2>()).norm(), 1e-12);
    EXPECT_NEAR(WrapAngle(d.z() - ref.z()), 0.0, 1e-12);
    const auto f_a = [&](const VectorXd& x) -> VectorXd { return Between(x, b); };
    const auto f_b = [&](const VectorXd& x) -> VectorXd { return Between(a, x); };
    EXPECT_LT((J_a - NumericJacobian(f_a, a, {2})).norm(), kJacobianTol);
    EXPECT_LT((J_b - NumericJacobian(f_b, b, {2})).norm(), kJacobianTol);
  }
}

TEST(TransformPoint, HandComputedValueAndJacobians) {
  const Point2 p = TransformPoint(Pose2(1, 1, kPi / 2), Point2(2, 0));
  EXPECT_NEAR(p.x(), 1.0, 1e-12);
  EXPECT_NEAR(p.y(), 3.0, 1e-12);
  const Point2 m(3.0, -1.5);
  for (const Pose2& a : SamplePoses()) {
    Matrix23 J_a;
    Matrix2 J_m;
    TransformPoint(a, m, &J_a, &J_m);
    const auto f_a = [&](const VectorXd& x) -> VectorXd { return TransformPoint(x, m); };
    const auto f_m = [&](const VectorXd& x) -> VectorXd { return TransformPoint(a, x); };
    EXPECT_LT((J_a - NumericJacobian(f_a, a)).norm(), kJacobianTol);
    EXPECT_LT((J_m - NumericJacobian(f_m, m)).norm(), kJacobianTol);
  }
}

TEST(InverseTransformPoint, UndoesTransformAndJacobiansMatch) {
  const Point2 m(3.0, -1.5);
  for (const Pose2& a : SamplePoses()) {
    EXPECT_LT((InverseTransformPoint(a, TransformPoint(a, m)) - m).norm(), 1e-12);
    Matrix23 J_a;
    Matrix2 J_p;
    InverseTransformPoint(a, m, &J_a, &J_p);
    const auto f_a = [&](const VectorXd& x) -> VectorXd { return InverseTransformPoint(x, m); };
    const auto f_p = [&](const VectorXd& x) -> VectorXd { return InverseTransformPoint(a, x); };
    EXPECT_LT((J_a - NumericJacobian(f_a, a)).norm(), kJacobianTol);
    EXPECT_LT((J_p - NumericJacobian(f_p, m)).norm(), kJacobianTol);
  }
}

TEST(ExpLog, HandComputedExp) {
  // A quarter circle of unit radius: v = (pi/2, 0), w = pi/2 ends at (1, 1, pi/2).
  const Pose2 p = Exp(Tangent2(kPi / 2, 0.0, kPi / 2));
  EXPECT_NEAR(p.x(), 1.0, 1e-12);
  EXPECT_NEAR(p.y(), 1.0, 1e-12);
  EXPECT_NEAR(p.z(), kPi / 2, 1e-12);
  // Pure translation.
  const Pose2 t = Exp(Tangent2(2.0, -1.0, 0.0));
  EXPECT_NEAR((t - Pose2(2.0, -1.0, 0.0)).norm(), 0.0, 1e-15);
}

TEST(ExpLog, RoundTripAndJacobians) {
  std::vector<Tangent2> taus = {Tangent2(0, 0, 0), Tangent2(1, 2, 1e-9), Tangent2(1, 2, 5e-5),
                                Tangent2(-1, 0.5, 2.0), Tangent2(3, -2, -3.1)};
  for (const Pose2& p : SamplePoses()) taus.push_back(Log(p));
  for (const Tangent2& tau : taus) {
    Matrix3 J_exp;
    const Pose2 p = Exp(tau, &J_exp);
    const Tangent2 back = Log(p);
    EXPECT_LT((back - tau).norm(), 1e-9) << tau.transpose();
    const auto f_exp = [&](const VectorXd& x) -> VectorXd { return Exp(x); };
    EXPECT_LT((J_exp - NumericJacobian(f_exp, tau, {2})).norm(), 1e-6) << tau.transpose();
    Matrix3 J_log;
    Log(p, &J_log);
    const auto f_log = [&](const VectorXd& x) -> VectorXd { return Log(x); };
    EXPECT_LT((J_log - NumericJacobian(f_log, p, {2})).norm(), 1e-6) << p.transpose();
  }
}

}  // namespace
}  // namespace cslam
