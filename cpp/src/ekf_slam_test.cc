// EKF-SLAM unit tests: the filter's linearizations against finite differences, the sparse
// update against a dense textbook EKF, the linear-Gaussian case against a hand-written
// Kalman filter, multi-rate inputs, feature management, the batch entry point, sub-maps.
#include "cslam/ekf_slam.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "cslam/chi_square.h"
#include "testing/ekf_sim.h"
#include "testing/jacobian_check.h"

namespace cslam {
namespace {

using testing::Gaussian;
using testing::NumericJacobian;

Eigen::MatrixXd RandomCovariance(int n, uint64_t seed, double scale) {
  Gaussian g(seed);
  Eigen::MatrixXd A(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) A(i, j) = g();
  return scale * (A * A.transpose() / n + 0.1 * Eigen::MatrixXd::Identity(n, n));
}

// A filter holding `m` features around the vehicle with a random dense covariance.
EkfSlam FilterWithFeatures(const EkfSlamOptions& o, int m, uint64_t seed, double scale = 0.05) {
  EkfSlam f(o, Pose2(1.0, -0.5, 0.4), Matrix3::Zero());
  const int vd = f.vehicle_state_dim();
  const int n = vd + 2 * m;
  Eigen::VectorXd x(n);
  x.head<3>() = Eigen::Vector3d(1.0, -0.5, 0.4);
  if (vd == 5) x.segment<2>(3) = Eigen::Vector2d(1.05, 0.97);
  Gaussian g(seed + 1);
  std::vector<int64_t> ids;
  for (int k = 0; k < m; ++k) {
    const double a = 2.0 * M_PI * k / m;
    x.segment<2>(vd + 2 * k) =
        Eigen::Vector2d(1.0 + 6.0 * std::cos(a) + 0.3 * g(), -0.5 + 6.0 * std::sin(a) + 0.3 * g());
    ids.push_back(100 + k);
  }
  f.SetState(x, RandomCovariance(n, seed, scale), ids, std::vector<bool>(m, true));
  return f;
}

double MaxAbs(const Eigen::MatrixXd& A) { return A.cwiseAbs().maxCoeff(); }

// --- options --------------------------------------------------------------------------------

TEST(EkfSlamOptions, ValidateNamesTheField) {
  EkfSlamOptions o;
  EXPECT_NO_THROW(o.Validate());
  o.range_sigma_m = 0.0;
  try {
    o.Validate();
    FAIL() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("range_sigma_m"), std::string::npos) << e.what();
  }
  o = EkfSlamOptions();
  o.individual_gate_probability = 1.0;
  EXPECT_THROW(o.Validate(), std::invalid_argument);
  o = EkfSlamOptions();
  o.new_feature_gate_probability = 0.5;  // below the individual gate
  EXPECT_THROW(o.Validate(), std::invalid_argument);
  EXPECT_THROW(EkfSlam(o, Pose2::Zero(), Matrix3::Zero()), std::invalid_argument);
}

TEST(EkfSlam, RejectsBadCovariances) {
  EkfSlamOptions o;
  Matrix3 bad = Matrix3::Identity();
  bad(0, 0) = -1.0;
  EXPECT_THROW(EkfSlam(o, Pose2::Zero(), bad), std::invalid_argument);
  EkfSlam f(o, Pose2::Zero(), Matrix3::Identity());
  EXPECT_THROW(f.UpdateGps(Point2(0, 0), -Matrix2::Identity()), std::invalid_argument);
  EXPECT_THROW(f.UpdateHeading(0.0, 0.0), std::invalid_argument);
  EXPECT_THROW(f.Predict(0.0, Eigen::Vector2d::Zero(), 0.0), std::invalid_argument);
  EkfSlam::ObservationRows z(1, 2);
  z << 3.0, 0.1;
  const std::vector<int64_t> two_ids = {1, 2};
  EXPECT_THROW(f.UpdateRangeBearing(z, &two_ids, Matrix2::Identity() * 0.01),
               std::invalid_argument);
  o.association = Association::kKnown;
  EkfSlam known(o, Pose2::Zero(), Matrix3::Identity());
  EXPECT_THROW(known.UpdateRangeBearing(z, nullptr, Matrix2::Identity() * 0.01),
               std::invalid_argument);
}

// --- prediction -----------------------------------------------------------------------------

// The covariance prediction must be J P J^T + Q with J the Jacobian of the whole-state
// prediction map (features unchanged) taken by finite differences, and Q = G Sigma G^T dt.
void CheckPredictionLinearization(bool estimate_scale) {
  EkfSlamOptions o;
  o.estimate_odometry_scale = estimate_scale;
  o.odometry_scale_random_walk = 1e-3;
  EkfSlam f = FilterWithFeatures(o, 4, 7);
  const Eigen::VectorXd x0 = f.state();
  const Eigen::MatrixXd P0 = f.covariance();
  const double dt = 0.2;
  const Eigen::Vector2d vel(1.3, -0.2);
  const double r = 0.4;
  f.Predict(dt, vel, r);
  const int vd = f.vehicle_state_dim();
  auto step = [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
    MotionInput in{vel.x(), vel.y(), r, 1.0, 1.0};
    if (vd == 5) {
      in.scale_uv = x(3);
      in.scale_r = x(4);
    }
    Eigen::VectorXd out = x;
    out.head<3>() = PredictPose(x.head<3>(), in, dt);
    return out;
  };
  const Eigen::MatrixXd J = NumericJacobian(step, x0, {2});
  MotionInput in{vel.x(), vel.y(), r, vd == 5 ? x0(3) : 1.0, vd == 5 ? x0(4) : 1.0};
  const Eigen::MatrixXd G = NumericJacobian(
                                [&](const Eigen::VectorXd& u) -> Eigen::VectorXd {
                                  MotionInput q = in;
                                  q.u_mps = u(0);
                                  q.v_mps = u(1);
                                  q.r_radps = u(2);
                                  return PredictPose(x0.head<3>(), q, dt);
                                },
                                Eigen::Vector3d(vel.x(), vel.y(), r), {2}) /
                            dt;
  Eigen::MatrixXd Q = Eigen::MatrixXd::Zero(x0.size(), x0.size());
  const Eigen::Vector3d s2(o.velocity_u_noise_density * o.velocity_u_noise_density,
                           o.velocity_v_noise_density * o.velocity_v_noise_density,
                           o.yaw_rate_noise_density * o.yaw_rate_noise_density);
  Q.topLeftCorner<3, 3>() = G * s2.asDiagonal() * G.transpose() * dt;
  if (vd == 5) Q.block<2, 2>(3, 3) = Eigen::Matrix2d::Identity() * 1e-6 * dt;
  const Eigen::MatrixXd P_expected = J * P0 * J.transpose() + Q;
  EXPECT_LT(MaxAbs(f.covariance() - P_expected), 1e-8);
  EXPECT_LT((f.state() - step(x0)).norm(), 1e-12);
}

TEST(EkfSlamPredict, CovarianceIsJacobianPropagationPlusQ) { CheckPredictionLinearization(false); }
TEST(EkfSlamPredict, WithOdometryScaleStates) { CheckPredictionLinearization(true); }

TEST(EkfSlamPredict, MultiRateInputsEqualExplicitSteps) {
  EkfSlamOptions o;
  o.max_prediction_step_s = 10.0;  // break only at input changes
  EkfSlam a(o, Pose2(0, 0, 0.1), Matrix3::Identity() * 0.01, 0);
  EkfSlam b(o, Pose2(0, 0, 0.1), Matrix3::Identity() * 0.01, 0);
  // Velocity at 0, 0.3 s; yaw rate at 0, 0.2 s; advance to 0.5 s.
  a.SetVelocity(0, 1.0, 0.1);
  a.SetYawRate(0, 0.2);
  a.SetVelocity(300000000, 1.5, -0.1);
  a.SetYawRate(200000000, -0.3);
  a.AdvanceTo(500000000);
  b.Predict(0.2, Eigen::Vector2d(1.0, 0.1), 0.2);
  b.Predict(0.1, Eigen::Vector2d(1.0, 0.1), -0.3);
  b.Predict(0.2, Eigen::Vector2d(1.5, -0.1), -0.3);
  EXPECT_EQ(a.time_ns(), 500000000);
  EXPECT_LT((a.state() - b.state()).norm(), 1e-12);
  EXPECT_LT(MaxAbs(a.covariance() - b.covariance()), 1e-14);
  EXPECT_EQ(a.health().velocity_dropout_s, 0.0);
}

TEST(EkfSlamPredict, InputDelayShiftsInputs) {
  EkfSlamOptions o;
  o.max_prediction_step_s = 10.0;
  o.input_delay_ns = 100000000;
  EkfSlam a(o, Pose2::Zero(), Matrix3::Zero(), 0);
  a.SetVelocity(0, 0.0, 0.0);
  a.SetYawRate(0, 0.0);
  a.SetVelocity(200000000, 2.0, 0.0);  // takes effect at 0.3 s
  a.AdvanceTo(500000000);
  EXPECT_NEAR(a.pose().x(), 2.0 * 0.2, 1e-12);
}

TEST(EkfSlamPredict, StaleInputCountsAsDropoutWithInflatedNoise) {
  EkfSlamOptions o;
  o.input_timeout_s = 0.5;
  EkfSlam fresh(o, Pose2::Zero(), Matrix3::Zero(), 0);
  EkfSlam stale(o, Pose2::Zero(), Matrix3::Zero(), 0);
  for (int k = 0; k <= 20; ++k) {
    fresh.SetVelocity(k * 100000000LL, 1.0, 0.0);
    fresh.SetYawRate(k * 100000000LL, 0.0);
  }
  stale.SetVelocity(0, 1.0, 0.0);
  stale.SetYawRate(0, 0.0);
  fresh.AdvanceTo(2000000000);
  stale.AdvanceTo(2000000000);
  EXPECT_NEAR(stale.health().velocity_dropout_s, 1.5, 1e-9);
  EXPECT_NEAR(stale.health().yaw_rate_dropout_s, 1.5, 1e-9);
  EXPECT_EQ(fresh.health().velocity_dropout_s, 0.0);
  // The held value keeps the boat moving; only the uncertainty differs.
  EXPECT_NEAR(stale.pose().x(), 2.0, 1e-12);
  const double sd = o.dropout_velocity_noise_density;
  const double sn = o.velocity_u_noise_density;
  EXPECT_NEAR(stale.pose_covariance()(0, 0), sn * sn * 0.5 + sd * sd * 1.5, 1e-12);
  EXPECT_NEAR(fresh.pose_covariance()(0, 0), sn * sn * 2.0, 1e-12);
  // Going back in time does nothing and is counted.
  stale.AdvanceTo(1000000000);
  EXPECT_EQ(stale.time_ns(), 2000000000);
  EXPECT_EQ(stale.health().late_events, 1);
}

TEST(EkfSlamPredict, AbsurdTimesAndInputsAreRefusedUntouched) {
  EkfSlam ekf(EkfSlamOptions(), Pose2::Zero(), Matrix3::Identity() * 0.01, 0);
  ekf.SetVelocity(0, 1.0, 0.0);
  // 2^63 - 1 ns at 0.1 s a step would be 9e10 steps: refused at once, nothing changed.
  EXPECT_THROW(ekf.AdvanceTo(std::numeric_limits<int64_t>::max()), std::invalid_argument);
  EXPECT_EQ(ekf.time_ns(), 0);
  EXPECT_THROW(ekf.SetVelocity(0, 1e300, 0.0), std::invalid_argument);
  EXPECT_THROW(ekf.SetYawRate(0, -1e300), std::invalid_argument);
  EXPECT_THROW(ekf.Predict(1e300, Eigen::Vector2d(1.0, 0.0), 0.0), std::invalid_argument);
  ekf.AdvanceTo(1000000000);
  EXPECT_TRUE(ekf.state().allFinite());
  EXPECT_NEAR(ekf.pose().x(), 1.0, 1e-12);
}

// --- linear-Gaussian special case -----------------------------------------------------------

// With u = v = 0 and equal u/v densities, the motion model is x_{k+1} = x_k + [0, 0, r dt] + w,
// w ~ N(0, diag(s^2 dt, s^2 dt, s_r^2 dt)); GPS (no lever arm) and heading are linear.
// The EKF must equal a textbook Kalman filter on that linear system.
TEST(EkfSlamLinear, StationaryTurningMatchesHandWrittenKalmanFilter) {
  EkfSlamOptions o;
  o.velocity_u_noise_density = 0.3;
  o.velocity_v_noise_density = 0.3;
  o.yaw_rate_noise_density = 0.02;
  o.gps_heading_gate_probability = 1.0 - 1e-12;
  const Matrix3 P0 = Eigen::Vector3d(0.5, 0.7, 0.05).asDiagonal();
  EkfSlam f(o, Pose2(1.0, 2.0, 0.3), P0);
  Eigen::Vector3d x(1.0, 2.0, 0.3);
  Eigen::Matrix3d P = P0;
  Gaussian g(5);
  for (int k = 0; k < 60; ++k) {
    const double dt = 0.05 + 0.1 * g.Uniform();
    const double r = 0.5 * g();
    f.Predict(dt, Eigen::Vector2d::Zero(), r);
    x(2) += r * dt;
    P += Eigen::Vector3d(0.09 * dt, 0.09 * dt, 0.0004 * dt).asDiagonal().toDenseMatrix();
    if (k % 3 == 0) {
      const Eigen::Vector2d z(1.0 + g(), 2.0 + g());
      const Eigen::Matrix2d R = Eigen::Vector2d(0.4, 0.2).asDiagonal();
      Eigen::Matrix<double, 2, 3> H = Eigen::Matrix<double, 2, 3>::Zero();
      H(0, 0) = H(1, 1) = 1.0;
      const Eigen::Matrix2d S = H * P * H.transpose() + R;
      const Eigen::Matrix<double, 3, 2> K = P * H.transpose() * S.inverse();
      const Eigen::Vector2d nu = z - H * x;
      x += K * nu;
      P = (Eigen::Matrix3d::Identity() - K * H) * P;
      const UpdateResult res = f.UpdateGps(z, R);
      EXPECT_TRUE(res.accepted);
      EXPECT_NEAR(res.nis, nu.dot(S.inverse() * nu), 1e-9);
    }
    if (k % 4 == 1) {
      const double z = x(2) + 0.1 * g();
      const double R = 0.01;
      const double S = P(2, 2) + R;
      const Eigen::Vector3d K = P.col(2) / S;
      const double nu = z - x(2);
      x += K * nu;
      P -= K * P.row(2);
      const UpdateResult res = f.UpdateHeading(z, R);
      EXPECT_NEAR(res.nis, nu * nu / S, 1e-9);
    }
    ASSERT_LT((f.state() - x).norm(), 1e-9) << k;
    ASSERT_LT(MaxAbs(f.covariance() - P), 1e-9) << k;
  }
}

// With the heading known exactly (zero variance, no yaw rate, no yaw noise) the position
// model is linear with a known rotation, and anisotropic u/v noise rotates into the map frame.
TEST(EkfSlamLinear, KnownHeadingMatchesHandWrittenKalmanFilter) {
  EkfSlamOptions o;
  o.velocity_u_noise_density = 0.4;
  o.velocity_v_noise_density = 0.1;
  o.yaw_rate_noise_density = 0.0;
  o.gps_heading_gate_probability = 1.0 - 1e-12;
  const double psi = 0.7;
  Matrix3 P0 = Matrix3::Zero();
  P0.topLeftCorner<2, 2>() << 0.3, 0.1, 0.1, 0.2;
  EkfSlam f(o, Pose2(0.0, 0.0, psi), P0);
  Eigen::Vector2d x(0.0, 0.0);
  Eigen::Matrix2d P = P0.topLeftCorner<2, 2>();
  const Eigen::Matrix2d Rot = Rotation(psi);
  Gaussian g(9);
  for (int k = 0; k < 80; ++k) {
    const double dt = 0.1;
    const Eigen::Vector2d vel(1.0 + 0.3 * g(), 0.2 * g());
    f.Predict(dt, vel, 0.0);
    x += Rot * vel * dt;
    P += Rot * Eigen::Vector2d(0.16, 0.01).asDiagonal() * Rot.transpose() * dt;
    if (k % 5 == 4) {
      const Eigen::Vector2d z = x + Eigen::Vector2d(g(), g()) * 0.5;
      Eigen::Matrix2d R;
      R << 0.25, 0.05, 0.05, 0.3;
      const Eigen::Matrix2d S = P + R;
      const Eigen::Matrix2d K = P * S.inverse();
      x += K * (z - x);
      P = (Eigen::Matrix2d::Identity() - K) * P;
      EXPECT_TRUE(f.UpdateGps(z, R).accepted);
    }
    ASSERT_LT((f.pose().head<2>() - x).norm(), 1e-9) << k;
    ASSERT_NEAR(f.pose().z(), psi, 1e-15);
    ASSERT_LT(MaxAbs(f.pose_covariance().topLeftCorner<2, 2>() - P), 1e-9) << k;
    ASSERT_LT(f.pose_covariance().row(2).cwiseAbs().maxCoeff(), 1e-15);
  }
}

// --- updates against a dense EKF ------------------------------------------------------------

// Textbook dense EKF update: K = P H^T S^-1, x += K nu, P = (I - K H) P (I - K H)^T + K R K^T.
void DenseUpdate(Eigen::VectorXd* x, Eigen::MatrixXd* P, const Eigen::MatrixXd& H,
                 const Eigen::VectorXd& nu, const Eigen::MatrixXd& R) {
  const Eigen::MatrixXd S = H * *P * H.transpose() + R;
  const Eigen::MatrixXd K = *P * H.transpose() * S.inverse();
  *x += K * nu;
  const Eigen::MatrixXd I_KH = Eigen::MatrixXd::Identity(x->size(), x->size()) - K * H;
  *P = I_KH * *P * I_KH.transpose() + K * R * K.transpose();
}

TEST(EkfSlamUpdate, SparseRangeBearingEqualsDenseEkfWithFiniteDifferenceJacobian) {
  for (bool scale : {false, true}) {
    EkfSlamOptions o;
    o.estimate_odometry_scale = scale;
    o.individual_gate_probability = 1.0 - 1e-12;
    o.new_feature_gate_probability = 1.0 - 1e-12;
    EkfSlam f = FilterWithFeatures(o, 6, 11);
    Eigen::VectorXd x = f.state();
    Eigen::MatrixXd P = f.covariance();
    const int k = 3;
    const int fi = f.vehicle_state_dim() + 2 * k;
    const Eigen::Vector2d z =
        RangeBearing(x.head<3>(), x.segment<2>(fi)) + Eigen::Vector2d(0.05, -0.01);
    Matrix2 R;
    R << 0.01, 0.001, 0.001, 0.0004;
    auto h = [&](const Eigen::VectorXd& s) -> Eigen::VectorXd {
      return RangeBearing(s.head<3>(), s.segment<2>(fi));
    };
    const Eigen::MatrixXd H = NumericJacobian(h, x, {1});
    Eigen::VectorXd nu = z - h(x);
    nu(1) = WrapAngle(nu(1));
    const double nis = nu.dot((H * P * H.transpose() + R).inverse() * nu);
    DenseUpdate(&x, &P, H, nu, R);
    EkfSlam::ObservationRows zr(1, 2);
    zr.row(0) = z.transpose();
    const std::vector<int64_t> ids = {100 + k};
    const std::vector<UpdateResult> res = f.UpdateRangeBearing(zr, &ids, R);
    ASSERT_EQ(res.size(), 1u);
    EXPECT_TRUE(res[0].accepted);
    EXPECT_EQ(res[0].feature_id, 100 + k);
    EXPECT_NEAR(res[0].nis, nis, 1e-6);
    EXPECT_LT((f.state() - x).norm(), 1e-8);
    EXPECT_LT(MaxAbs(f.covariance() - P), 1e-8);
  }
}

TEST(EkfSlamUpdate, GpsWithLeverArmEqualsDenseEkf) {
  EkfSlamOptions o;
  o.gps_antenna_x_m = 0.8;
  o.gps_antenna_y_m = -0.3;
  o.gps_heading_gate_probability = 1.0 - 1e-12;
  EkfSlam f = FilterWithFeatures(o, 3, 21);
  Eigen::VectorXd x = f.state();
  Eigen::MatrixXd P = f.covariance();
  auto h = [&](const Eigen::VectorXd& s) -> Eigen::VectorXd {
    return GpsPosition(s.head<3>(), Point2(0.8, -0.3));
  };
  const Eigen::MatrixXd H = NumericJacobian(h, x);
  const Eigen::Vector2d z = h(x) + Eigen::Vector2d(0.3, -0.2);
  const Matrix2 R = Matrix2::Identity() * 0.2;
  DenseUpdate(&x, &P, H, z - h(x), R);
  EXPECT_TRUE(f.UpdateGps(z, R).accepted);
  EXPECT_LT((f.state() - x).norm(), 1e-8);
  EXPECT_LT(MaxAbs(f.covariance() - P), 1e-8);
}

TEST(EkfSlamUpdate, FeatureInitializationCarriesFullCrossCovariance) {
  EkfSlamOptions o;
  o.association = Association::kKnown;
  EkfSlam f = FilterWithFeatures(o, 3, 31);
  const Eigen::VectorXd x = f.state();
  const Eigen::MatrixXd P = f.covariance();
  const Eigen::Vector2d z(4.0, 0.6);
  Matrix2 R;
  R << 0.02, 0.0, 0.0, 0.001;
  // Augmentation map [x; z] -> [x; g(x_v, z)], Jacobian by finite differences.
  const int n = static_cast<int>(x.size());
  Eigen::VectorXd xz(n + 2);
  xz << x, z;
  auto aug = [&](const Eigen::VectorXd& s) -> Eigen::VectorXd {
    Eigen::VectorXd out(n + 2);
    out << s.head(n), InverseRangeBearing(s.head<3>(), s.tail<2>());
    return out;
  };
  const Eigen::MatrixXd J = NumericJacobian(aug, xz);
  Eigen::MatrixXd Pz = Eigen::MatrixXd::Zero(n + 2, n + 2);
  Pz.topLeftCorner(n, n) = P;
  Pz.bottomRightCorner<2, 2>() = R;
  const Eigen::MatrixXd P_expected = J * Pz * J.transpose();
  EkfSlam::ObservationRows zr(1, 2);
  zr.row(0) = z.transpose();
  const std::vector<int64_t> ids = {7};
  const std::vector<UpdateResult> res = f.UpdateRangeBearing(zr, &ids, R);
  EXPECT_EQ(ReasonName(res[0].reason), std::string("initialized"));
  EXPECT_EQ(f.num_features(), 4);
  EXPECT_LT((f.state() - aug(xz)).norm(), 1e-12);
  EXPECT_LT(MaxAbs(f.covariance() - P_expected), 1e-8);
}

TEST(EkfSlamUpdate, OutliersAreGatedAndReported) {
  EkfSlamOptions o;
  EkfSlam f = FilterWithFeatures(o, 4, 41, 0.001);
  const Pose2 before = f.pose();
  EXPECT_EQ(f.UpdateGps(before.head<2>() + Point2(50.0, 0.0), Matrix2::Identity()).reason,
            UpdateReason::kGated);
  EXPECT_EQ(f.UpdateHeading(before.z() + 2.0, 1e-4).reason, UpdateReason::kGated);
  EkfSlam::ObservationRows z(1, 2);
  z << 20.0, 0.0;
  const std::vector<int64_t> ids = {101};
  const std::vector<UpdateResult> res = f.UpdateRangeBearing(z, &ids, Matrix2::Identity() * 1e-3);
  EXPECT_EQ(res[0].reason, UpdateReason::kGated);
  EXPECT_FALSE(res[0].accepted);
  EXPECT_GT(res[0].nis, ChiSquareQuantile(o.individual_gate_probability, 2));
  EXPECT_EQ((f.pose() - before).norm(), 0.0);
  EXPECT_EQ(f.counts().gated, 3);
  EXPECT_EQ(f.UpdateGps(Point2(NAN, 0.0), Matrix2::Identity()).reason, UpdateReason::kNonFinite);
}

// --- one covariance per observation ---------------------------------------------------------

// Pose known exactly and two uncorrelated features with covariance p I: each row's update
// touches only its own feature, and the closed forms below follow from H_m alone.
// Feature 1 at (5, 0), zhat = (5, 0): H_m = [[1, 0], [0, 1/5]], S = diag(p + r_r, p/25 + r_b),
// K = p H_m^T S^-1 = diag(p/S_0, p/(5 S_1)), P+ = diag(p - p^2/S_0, p - p^2/(25 S_1)).
// Feature 2 at (0, 4), zhat = (4, pi/2): H_m = [[0, 1], [-1/4, 0]], S = diag(p + r_r, p/16 + r_b),
// K = [[0, -p/(4 S_1)], [p/S_0, 0]], P+ = diag(p - p^2/(16 S_1), p - p^2/S_0).
TEST(EkfSlamPerRowCovariance, KnownUpdateMatchesHandDerivedValues) {
  EkfSlamOptions o;
  o.association = Association::kKnown;
  const double p = 0.04;
  EkfSlam f(o, Pose2::Zero(), Matrix3::Zero());
  Eigen::VectorXd x(7);
  x << 0, 0, 0, 5, 0, 0, 4;
  Eigen::MatrixXd P = Eigen::MatrixXd::Zero(7, 7);
  P.bottomRightCorner<4, 4>() = p * Eigen::MatrixXd::Identity(4, 4);
  f.SetState(x, P, {1, 2}, {true, true});
  EkfSlam::ObservationRows z(2, 2);
  z << 5.1, 0.02, 3.9, M_PI / 2 - 0.03;
  // A 2 cm / 0.01 rad corner and a 30 cm / 0.05 rad point.
  const std::vector<Matrix2> R = {Eigen::Vector2d(0.0004, 1e-4).asDiagonal(),
                                  Eigen::Vector2d(0.09, 0.0025).asDiagonal()};
  const std::vector<int64_t> ids = {1, 2};
  const std::vector<UpdateResult> res = f.UpdateRangeBearing(z, &ids, R);
  ASSERT_EQ(res.size(), 2u);

  const double s10 = p + 0.0004, s11 = p / 25 + 1e-4;
  const double s20 = p + 0.09, s21 = p / 16 + 0.0025;
  EXPECT_NEAR(res[0].nis, 0.1 * 0.1 / s10 + 0.02 * 0.02 / s11, 1e-12);
  EXPECT_NEAR(res[1].nis, 0.1 * 0.1 / s20 + 0.03 * 0.03 / s21, 1e-12);
  const Eigen::VectorXd xs = f.state();
  EXPECT_EQ(xs.head<3>(), Eigen::Vector3d::Zero());  // zero pose covariance: pose untouched
  EXPECT_NEAR(xs(3), 5.0 + p / s10 * 0.1, 1e-12);
  EXPECT_NEAR(xs(4), p / (5 * s11) * 0.02, 1e-12);
  EXPECT_NEAR(xs(5), -p / (4 * s21) * -0.03, 1e-12);
  EXPECT_NEAR(xs(6), 4.0 + p / s20 * -0.1, 1e-12);
  const Eigen::MatrixXd C = f.covariance();
  EXPECT_NEAR(C(3, 3), p - p * p / s10, 1e-14);
  EXPECT_NEAR(C(4, 4), p - p * p / (25 * s11), 1e-14);
  EXPECT_NEAR(C(5, 5), p - p * p / (16 * s21), 1e-14);
  EXPECT_NEAR(C(6, 6), p - p * p / s20, 1e-14);
  EXPECT_LT(MaxAbs(C.topLeftCorner<3, 7>()), 1e-15);
  EXPECT_LT(std::abs(C(3, 5)) + std::abs(C(3, 6)) + std::abs(C(4, 5)) + std::abs(C(4, 6)), 1e-15);
}

TEST(EkfSlamPerRowCovariance, SequentialKnownUpdatesEqualDenseEkfWithEachRowsR) {
  EkfSlamOptions o;
  o.estimate_odometry_scale = true;
  o.individual_gate_probability = 1.0 - 1e-12;
  o.new_feature_gate_probability = 1.0 - 1e-12;
  EkfSlam f = FilterWithFeatures(o, 6, 12);
  Eigen::VectorXd x = f.state();
  Eigen::MatrixXd P = f.covariance();
  const int vd = f.vehicle_state_dim();
  const std::vector<int> ks = {1, 3, 4};
  std::vector<Matrix2> R(3);
  R[0] << 0.0004, 0.00002, 0.00002, 0.00001;
  R[1] << 0.09, -0.003, -0.003, 0.0025;
  R[2] << 0.01, 0.0, 0.0, 0.0004;
  EkfSlam::ObservationRows z(3, 2);
  std::vector<int64_t> ids;
  for (int q = 0; q < 3; ++q) {
    const int fi = vd + 2 * ks[q];
    z.row(q) = (RangeBearing(x.head<3>(), x.segment<2>(fi)) + Eigen::Vector2d(0.04, -0.01 * q))
                   .transpose();
    ids.push_back(100 + ks[q]);
  }
  std::vector<double> nis;
  for (int q = 0; q < 3; ++q) {  // the core re-linearizes after each row: so does this
    const int fi = vd + 2 * ks[q];
    auto h = [&](const Eigen::VectorXd& s) -> Eigen::VectorXd {
      return RangeBearing(s.head<3>(), s.segment<2>(fi));
    };
    const Eigen::MatrixXd H = NumericJacobian(h, x, {1});
    Eigen::VectorXd nu = z.row(q).transpose() - h(x);
    nu(1) = WrapAngle(nu(1));
    nis.push_back(nu.dot((H * P * H.transpose() + R[q]).inverse() * nu));
    DenseUpdate(&x, &P, H, nu, R[q]);
  }
  const std::vector<UpdateResult> res = f.UpdateRangeBearing(z, &ids, R);
  for (int q = 0; q < 3; ++q) {
    EXPECT_TRUE(res[q].accepted);
    EXPECT_NEAR(res[q].nis, nis[q], 1e-6 * (1.0 + nis[q])) << q;
  }
  EXPECT_LT((f.state() - x).norm(), 1e-8);
  EXPECT_LT(MaxAbs(f.covariance() - P), 1e-8);
}

// Unknown association on a scan with a non-finite row first: the finite rows are renumbered
// for association, and each must still be paired with its own covariance.
TEST(EkfSlamPerRowCovariance, UnknownAssociationKeepsEachRowsRAfterNonFiniteRows) {
  for (Association mode : {Association::kNearestNeighbour, Association::kJcbb}) {
    EkfSlamOptions o;
    o.association = mode;
    EkfSlam unknown = FilterWithFeatures(o, 6, 13, 0.01);
    EkfSlam known = FilterWithFeatures(o, 6, 13, 0.01);
    const Eigen::VectorXd x = unknown.state();
    EkfSlam::ObservationRows z(3, 2);
    z.row(0) << NAN, 0.3;
    z.row(1) = (RangeBearing(x.head<3>(), x.segment<2>(3 + 2 * 2)) + Eigen::Vector2d(0.05, 0.01))
                   .transpose();
    z.row(2) = (RangeBearing(x.head<3>(), x.segment<2>(3 + 2 * 5)) + Eigen::Vector2d(-0.2, 0.02))
                   .transpose();
    const std::vector<Matrix2> R = {Matrix2::Identity(), Eigen::Vector2d(0.0004, 1e-5).asDiagonal(),
                                    Eigen::Vector2d(0.09, 0.003).asDiagonal()};
    const std::vector<UpdateResult> ru = unknown.UpdateRangeBearing(z, nullptr, R);
    EXPECT_EQ(ru[0].reason, UpdateReason::kNonFinite);
    EXPECT_EQ(ru[1].feature_id, 102);
    EXPECT_EQ(ru[2].feature_id, 105);
    const EkfSlam::ObservationRows zk = z.bottomRows(2);
    const std::vector<int64_t> ids = {102, 105};
    const std::vector<UpdateResult> rk =
        known.UpdateRangeBearing(zk, &ids, std::vector<Matrix2>{R[1], R[2]});
    for (int q = 0; q < 2; ++q) EXPECT_EQ(ru[q + 1].nis, rk[q].nis);
    EXPECT_EQ(unknown.state(), known.state());
    EXPECT_EQ(unknown.covariance(), known.covariance());
  }
}

// The shared-covariance overloads are the per-row ones with the covariance repeated, to the
// last bit, in every association mode.
TEST(EkfSlamPerRowCovariance, SharedCovarianceEqualsRepeatedPerRowCovariance) {
  for (Association mode :
       {Association::kKnown, Association::kNearestNeighbour, Association::kJcbb}) {
    EkfSlamOptions o;
    o.association = mode;
    EkfSlam a = FilterWithFeatures(o, 8, 14, 0.01);
    EkfSlam b = FilterWithFeatures(o, 8, 14, 0.01);
    const Eigen::VectorXd x = a.state();
    Gaussian g(15);
    EkfSlam::ObservationRows z(5, 2);
    std::vector<int64_t> ids;
    for (int q = 0; q < 4; ++q) {
      z.row(q) = (RangeBearing(x.head<3>(), x.segment<2>(3 + 2 * (2 * q))) +
                  Eigen::Vector2d(0.1 * g(), 0.01 * g()))
                     .transpose();
      ids.push_back(100 + 2 * q);
    }
    z.row(4) << 3.0, 2.5;  // a new feature
    ids.push_back(500);
    Matrix2 R;
    R << 0.02, 0.001, 0.001, 0.0004;
    const std::vector<int64_t>* id_ptr = mode == Association::kKnown ? &ids : nullptr;
    if (mode != Association::kKnown) {
      EXPECT_EQ(a.Associate(z, R, mode), b.Associate(z, std::vector<Matrix2>(5, R), mode));
    }
    const std::vector<UpdateResult> ra = a.UpdateRangeBearing(z, id_ptr, R);
    const std::vector<UpdateResult> rb =
        b.UpdateRangeBearing(z, id_ptr, std::vector<Matrix2>(5, R));
    for (int q = 0; q < 5; ++q) {
      EXPECT_EQ(ra[q].reason, rb[q].reason);
      EXPECT_EQ(ra[q].feature_id, rb[q].feature_id);
      if (!std::isnan(ra[q].nis)) {
        EXPECT_EQ(ra[q].nis, rb[q].nis);
      }
    }
    EXPECT_EQ(ra[4].reason, UpdateReason::kInitialized);
    EXPECT_EQ(a.state(), b.state());
    EXPECT_EQ(a.covariance(), b.covariance());
  }
}

TEST(EkfSlamPerRowCovariance, RejectsBadCovariancesNamingTheRow) {
  EkfSlamOptions o;
  EkfSlam f = FilterWithFeatures(o, 3, 16);
  EkfSlam::ObservationRows z(2, 2);
  z << 5.0, 0.1, 6.0, -0.2;
  const Matrix2 good = Matrix2::Identity() * 0.01;
  auto message = [&](const std::vector<Matrix2>& R, bool associate) {
    try {
      if (associate) {
        f.Associate(z, R, Association::kJcbb);
      } else {
        f.UpdateRangeBearing(z, nullptr, R);
      }
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  Matrix2 asym = good;
  asym(0, 1) = 0.001;
  Matrix2 indefinite;
  indefinite << 0.01, 0.02, 0.02, 0.01;
  Matrix2 nan = good;
  nan(1, 1) = NAN;
  const Eigen::VectorXd x0 = f.state();
  for (bool associate : {false, true}) {
    EXPECT_NE(message({good}, associate).find("one entry per observation (2), got 1"),
              std::string::npos);
    EXPECT_NE(message({good, asym}, associate).find("covariances[1] must be symmetric"),
              std::string::npos);
    EXPECT_NE(message({indefinite, good}, associate).find("covariances[0] must be symmetric"),
              std::string::npos);
    EXPECT_NE(message({good, nan}, associate).find("covariances[1] must be finite"),
              std::string::npos);
    EXPECT_NE(message({good, -good}, associate).find("covariances[1]"), std::string::npos);
  }
  // The shared-covariance overloads name the covariance, not a row.
  try {
    f.Associate(z, indefinite, Association::kNearestNeighbour);
    ADD_FAILURE() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()),
              "EkfSlam::Associate: covariance must be symmetric positive definite");
  }
  EXPECT_THROW(f.UpdateRangeBearing(z, nullptr, nan), std::invalid_argument);
  EXPECT_EQ(f.state(), x0);  // misuse is caught before anything changes
  EXPECT_EQ(f.counts().accepted + f.counts().initialized, 0);
}

// Two well-known features 0.5 m apart across the line of sight at 5 m. A corner (2 cm, 0.004
// rad) is seen on feature A; a point (30 cm, 0.06 rad) from feature B lands 0.1 m on A's far
// side (a 2-sigma draw). With the scan's largest covariance for both rows, the swapped pairing
// {corner -> B, point -> A} has the smaller joint NIS (about 2.9 against 4.0) and JCBB takes
// it; with each row's own covariance the corner is 25 sigma from B and only the true pairing
// is jointly compatible.
TEST(EkfSlamPerRowCovariance, JcbbWithSharedLargestCovarianceSwapsPairingsPerRowDoesNot) {
  EkfSlamOptions o;
  o.association = Association::kJcbb;
  EkfSlam f(o, Pose2::Zero(), Matrix3::Identity() * 1e-8);
  Eigen::VectorXd x(7);
  x << 0, 0, 0, 5.0, 0.0, 5.0, 0.5;
  Eigen::MatrixXd P = Eigen::MatrixXd::Identity(7, 7) * 1e-4;
  P.topLeftCorner<3, 3>() = Matrix3::Identity() * 1e-8;
  f.SetState(x, P, {10, 11}, {true, true});
  EkfSlam::ObservationRows z(2, 2);
  z.row(0) = RangeBearing(Pose2::Zero(), Point2(5.0, 0.005)).transpose();
  z.row(1) = RangeBearing(Pose2::Zero(), Point2(5.0, -0.1)).transpose();
  const Matrix2 corner = Eigen::Vector2d(0.02 * 0.02, 0.004 * 0.004).asDiagonal();
  const Matrix2 point = Eigen::Vector2d(0.3 * 0.3, 0.06 * 0.06).asDiagonal();
  const Matrix2 largest = corner.cwiseMax(point);  // what the estimator used to pass

  EXPECT_EQ(f.Associate(z, largest, Association::kJcbb), std::vector<int>({1, 0}));
  const std::vector<Matrix2> own = {corner, point};
  EXPECT_EQ(f.Associate(z, own, Association::kJcbb), std::vector<int>({0, 1}));
  // Nearest neighbour is right in both cases here (it takes the corner's 0-distance first).
  EXPECT_EQ(f.Associate(z, own, Association::kNearestNeighbour), std::vector<int>({0, 1}));

  EkfSlam shared = f;
  const std::vector<UpdateResult> rs = shared.UpdateRangeBearing(z, nullptr, largest);
  EXPECT_EQ(rs[0].feature_id, 11);
  EXPECT_EQ(rs[1].feature_id, 10);
  const std::vector<UpdateResult> rp = f.UpdateRangeBearing(z, nullptr, own);
  ASSERT_TRUE(rp[0].accepted && rp[1].accepted);
  EXPECT_EQ(rp[0].feature_id, 10);
  EXPECT_EQ(rp[1].feature_id, 11);
  // Feature A moves across the line of sight by the gain of the corner's own lateral variance
  // (5 m x 0.004 rad)^2: 1e-4 / (1e-4 + 4e-4) of the 5 mm offset.
  EXPECT_NEAR(f.feature_positions()(0, 1), 0.005 * 0.2, 1e-5);
}

// A boat circling among landmarks, each observation a corner (2 cm, 0.003 rad) or a point
// (30 cm, 0.03 rad) at random, its noise drawn from its own covariance. The filter given each
// row's covariance must be consistent (run-averaged pose NEES inside its chi-square bounds);
// the shared-largest workaround is conservative (NEES below 3) and less accurate. Measured
// (40 runs): per-row NEES 3.35, RMSE 0.107 m, sigma 0.095 m; shared-largest NEES 2.59, RMSE
// 0.168 m, sigma 0.176 m.
struct HeteroscedasticResult {
  double nees_mean = 0.0;
  double nees_fraction_inside = 0.0;
  double position_rmse_m = 0.0;
  double position_sigma_m = 0.0;  // sqrt of the mean of trace(P_xy)
  int wrong_associations = 0;
};

HeteroscedasticResult RunHeteroscedastic(bool per_row, int runs) {
  const double dt = 0.1;
  const int steps = 300;
  const int scan_every = 10;
  EkfSlamOptions o;
  o.velocity_u_noise_density = 0.05;
  o.velocity_v_noise_density = 0.03;
  o.yaw_rate_noise_density = 0.005;
  o.association = Association::kJcbb;
  o.max_range_m = 10.0;
  o.delete_after_misses = 1000;
  std::vector<Point2> landmarks;
  for (const Point2& q : testing::RingLandmarks(8, 12.0, 0.5, 1))
    landmarks.push_back(q + Point2(0, 8));
  for (const Point2& q : testing::RingLandmarks(6, 4.0, 0.3, 2))
    landmarks.push_back(q + Point2(0, 8));
  const Matrix2 corner = Eigen::Vector2d(0.02 * 0.02, 0.003 * 0.003).asDiagonal();
  const Matrix2 point = Eigen::Vector2d(0.3 * 0.3, 0.03 * 0.03).asDiagonal();
  const int scans = steps / scan_every;
  std::vector<double> nees_sum(scans, 0.0);
  double se = 0.0, var = 0.0;
  HeteroscedasticResult out;
  for (int run = 0; run < runs; ++run) {
    Gaussian g(7000 + run);
    EkfSlam f(o, Pose2::Zero(), Matrix3::Zero());
    Pose2 truth = Pose2::Zero();
    std::map<int64_t, int> feature_to_landmark;
    for (int k = 1; k <= steps; ++k) {
      const Eigen::Vector2d vel(1.0 + o.velocity_u_noise_density / std::sqrt(dt) * g(),
                                o.velocity_v_noise_density / std::sqrt(dt) * g());
      const double r = 1.0 / 8.0 + o.yaw_rate_noise_density / std::sqrt(dt) * g();
      truth = PredictPose(truth, {1.0, 0.0, 1.0 / 8.0, 1.0, 1.0}, dt);
      f.Predict(dt, vel, r);
      if (k % scan_every != 0) continue;
      EkfSlam::ObservationRows z(0, 2);
      std::vector<Matrix2> R;
      std::vector<int> which;
      for (int l = 0; l < static_cast<int>(landmarks.size()); ++l) {
        const Vector2 zt = RangeBearing(truth, landmarks[l]);
        if (zt(0) > o.max_range_m) continue;
        const Matrix2& Rl = g.Uniform() < 0.5 ? corner : point;
        z.conservativeResize(z.rows() + 1, 2);
        z.row(z.rows() - 1) << zt(0) + std::sqrt(Rl(0, 0)) * g(),
            WrapAngle(zt(1) + std::sqrt(Rl(1, 1)) * g());
        R.push_back(Rl);
        which.push_back(l);
      }
      std::vector<UpdateResult> res;
      if (per_row) {
        res = f.UpdateRangeBearing(z, nullptr, R);
      } else {
        Matrix2 largest = Matrix2::Zero();
        for (const Matrix2& Ri : R) largest = largest.cwiseMax(Ri);
        res = f.UpdateRangeBearing(z, nullptr, largest);
      }
      for (size_t q = 0; q < res.size(); ++q) {
        if (res[q].reason == UpdateReason::kInitialized) {
          feature_to_landmark[res[q].feature_id] = which[q];
        } else if (res[q].reason == UpdateReason::kAccepted &&
                   feature_to_landmark.at(res[q].feature_id) != which[q]) {
          ++out.wrong_associations;
        }
      }
      Eigen::Vector3d e = truth - f.pose();
      e(2) = WrapAngle(e(2));
      nees_sum[k / scan_every - 1] += testing::Nees(e, f.pose_covariance());
      se += e.head<2>().squaredNorm();
      var += f.pose_covariance().topLeftCorner<2, 2>().trace();
    }
  }
  const double lo = ChiSquareQuantile(0.025, 3 * runs) / runs;
  const double hi = ChiSquareQuantile(0.975, 3 * runs) / runs;
  int inside = 0;
  for (double s : nees_sum) {
    out.nees_mean += s / runs / scans;
    if (s / runs >= lo && s / runs <= hi) ++inside;
  }
  out.nees_fraction_inside = static_cast<double>(inside) / scans;
  out.position_rmse_m = std::sqrt(se / (runs * scans));
  out.position_sigma_m = std::sqrt(var / (runs * scans));
  std::printf(
      "%s: pose NEES mean %.3f (bounds per scan [%.3f, %.3f], %.0f%% inside), position RMSE "
      "%.4f m, filter sigma %.4f m, %d wrong associations\n",
      per_row ? "per-row R" : "shared largest R", out.nees_mean, lo, hi,
      100 * out.nees_fraction_inside, out.position_rmse_m, out.position_sigma_m,
      out.wrong_associations);
  return out;
}

TEST(EkfSlamPerRowCovariance, HeteroscedasticNeesConsistentAndTighterThanSharedLargest) {
  constexpr int kRuns = 40;
  const HeteroscedasticResult per_row = RunHeteroscedastic(true, kRuns);
  const HeteroscedasticResult shared = RunHeteroscedastic(false, kRuns);
  EXPECT_EQ(per_row.wrong_associations, 0);
  // 95 % of the scans are expected inside their interval; 85 % allows for the spread of 30
  // correlated checks (as in ekf_consistency_test.cc).
  EXPECT_GE(per_row.nees_fraction_inside, 0.85);
  // Time-averaged NEES against its interval over all runs and scans taken as independent,
  // with the 10 % allowance of ekf_consistency_test.cc for their correlation.
  const double n = kRuns * 30.0;
  const double lo = ChiSquareQuantile(0.025, 3 * n) / n;
  const double hi = ChiSquareQuantile(0.975, 3 * n) / n;
  EXPECT_GT(per_row.nees_mean, 0.9 * lo);
  EXPECT_LT(per_row.nees_mean, 1.1 * hi);
  // The workaround overstates its uncertainty (below the interval: conservative) ...
  EXPECT_LT(shared.nees_mean, lo);
  // ... and is less accurate, by a margin well outside Monte Carlo noise.
  EXPECT_LT(per_row.position_rmse_m, 0.8 * shared.position_rmse_m);
  EXPECT_LT(per_row.position_sigma_m, 0.8 * shared.position_sigma_m);
}

// --- feature management ---------------------------------------------------------------------

TEST(EkfSlamFeatures, TentativeFeaturesArePromotedAndSpuriousOnesDeleted) {
  EkfSlamOptions o;
  o.association = Association::kNearestNeighbour;
  o.promote_after_observations = 2;
  o.delete_after_misses = 3;
  o.max_range_m = 30.0;
  EkfSlam f(o, Pose2::Zero(), Matrix3::Identity() * 1e-4);
  const std::vector<Point2> landmarks = {{5.0, 0.0}, {0.0, 6.0}};
  const Point2 spurious(-4.0, -4.0);
  const Matrix2 R = Eigen::Vector2d(1e-4, 1e-6).asDiagonal();
  auto scan = [&](bool with_spurious) {
    EkfSlam::ObservationRows z(landmarks.size() + (with_spurious ? 1 : 0), 2);
    for (size_t k = 0; k < landmarks.size(); ++k)
      z.row(k) = RangeBearing(Pose2::Zero(), landmarks[k]).transpose();
    if (with_spurious) z.row(landmarks.size()) = RangeBearing(Pose2::Zero(), spurious).transpose();
    return f.UpdateRangeBearing(z, nullptr, R);
  };
  std::vector<UpdateResult> r = scan(true);
  ASSERT_EQ(f.num_features(), 3);
  for (const UpdateResult& u : r) EXPECT_EQ(u.reason, UpdateReason::kInitialized);
  EXPECT_EQ(f.feature_confirmed(), std::vector<bool>({false, false, false}));
  r = scan(false);
  EXPECT_EQ(r[0].reason, UpdateReason::kAccepted);
  EXPECT_EQ(r[0].feature_id, 0);
  EXPECT_EQ(r[1].feature_id, 1);
  EXPECT_EQ(f.feature_confirmed(), std::vector<bool>({false, false, false}));
  scan(false);  // second re-observation: promoted; the spurious one has missed twice
  EXPECT_EQ(f.feature_confirmed(), std::vector<bool>({true, true, false}));
  EXPECT_EQ(f.num_features(), 3);
  scan(false);  // third miss: deleted
  ASSERT_EQ(f.num_features(), 2);
  EXPECT_EQ(f.feature_ids(), std::vector<int64_t>({0, 1}));
  EXPECT_EQ(f.health().deleted_features, 1);
  EXPECT_EQ(f.health().promoted_features, 2);
  EXPECT_EQ(f.state_dim(), 7);
  // The covariance left behind is the old one with the deleted rows/columns removed.
  const Eigen::MatrixXd C = f.covariance();
  EXPECT_LT(MaxAbs(C - C.transpose()), 1e-15);
  EXPECT_GT(C.ldlt().vectorD().minCoeff(), 0.0);
}

TEST(EkfSlamFeatures, FeaturesOutsideTheFieldOfViewAreNotMissed) {
  EkfSlamOptions o;
  o.association = Association::kNearestNeighbour;
  o.delete_after_misses = 1;
  o.field_of_view_rad = M_PI / 2;  // +-45 degrees
  EkfSlam f(o, Pose2::Zero(), Matrix3::Identity() * 1e-4);
  const Matrix2 R = Eigen::Vector2d(1e-4, 1e-6).asDiagonal();
  EkfSlam::ObservationRows z(2, 2);
  z << 5.0, 0.0, 5.0, 2.0;  // the second one lies outside the field of view later
  f.UpdateRangeBearing(z, nullptr, R);
  EkfSlam::ObservationRows empty(0, 2);
  f.UpdateRangeBearing(empty, nullptr, R);
  ASSERT_EQ(f.num_features(), 1);
  EXPECT_EQ(f.feature_ids()[0], 1);
}

// --- batch ----------------------------------------------------------------------------------

TEST(EkfSlamRun, BatchEqualsCallByCall) {
  EkfSlamOptions o;
  o.association = Association::kJcbb;
  const std::vector<Point2> lm = {{4, 1}, {2, 5}, {-3, 3}, {6, -4}};
  std::vector<int64_t> t;
  std::vector<int32_t> kind;
  std::vector<double> values;
  std::vector<int64_t> fid;
  auto push = [&](int64_t tt, EventKind k, std::array<double, 5> v, int64_t id = -1) {
    t.push_back(tt);
    kind.push_back(static_cast<int32_t>(k));
    values.insert(values.end(), v.begin(), v.end());
    fid.push_back(id);
  };
  Pose2 truth(0, 0, 0);  // the true pose at t_k
  for (int k = 0; k < 50; ++k) {
    const int64_t tk = k * 100000000LL;
    push(tk, EventKind::kOdometry, {1.0, 0.2, 0, 0, 0});
    if (k % 5 == 4) {
      for (const Point2& m : lm) {
        const Vector2 z = RangeBearing(truth, m);
        push(tk, EventKind::kRangeBearing, {z(0), z(1), 0, 0, 0});
      }
      push(tk, EventKind::kGps, {truth.x(), truth.y(), 0.5, 0.5, 0.0});
      push(tk, EventKind::kHeading, {truth.z(), 0.01, 0, 0, 0});
    }
    truth = PredictPose(truth, {1.0, 0.0, 0.2, 1.0, 1.0}, 0.1);
  }
  EkfSlam batch(o, Pose2::Zero(), Matrix3::Identity() * 1e-3);
  BatchEvents ev;
  ev.t_ns = t.data();
  ev.kind = kind.data();
  ev.values = values.data();
  ev.feature_id = fid.data();
  ev.n = static_cast<int64_t>(t.size());
  const BatchOutput out = batch.Run(ev);

  EkfSlam step(o, Pose2::Zero(), Matrix3::Identity() * 1e-3);
  const Matrix2 R_rb =
      Eigen::Vector2d(o.range_sigma_m * o.range_sigma_m, o.bearing_sigma_rad * o.bearing_sigma_rad)
          .asDiagonal();
  size_t e = 0;
  int rows = 0;
  while (e < t.size()) {
    step.AdvanceTo(t[e]);
    const double* v = &values[5 * e];
    if (kind[e] == static_cast<int32_t>(EventKind::kOdometry)) {
      step.SetVelocity(t[e], v[0], 0.0);
      step.SetYawRate(t[e], v[1]);
    } else if (kind[e] == static_cast<int32_t>(EventKind::kGps)) {
      step.UpdateGps(Point2(v[0], v[1]), Eigen::Vector2d(v[2], v[3]).asDiagonal());
    } else if (kind[e] == static_cast<int32_t>(EventKind::kHeading)) {
      step.UpdateHeading(v[0], v[1]);
    } else {
      EkfSlam::ObservationRows z(lm.size(), 2);
      for (size_t q = 0; q < lm.size(); ++q)
        z.row(q) << values[5 * (e + q)], values[5 * (e + q) + 1];
      step.UpdateRangeBearing(z, nullptr, R_rb);
      e += lm.size();
      rows += static_cast<int>(lm.size());
      continue;
    }
    ++e;
    ++rows;
  }
  EXPECT_EQ(static_cast<int>(out.t_ns.size()), rows);
  EXPECT_LT((batch.state() - step.state()).norm(), 1e-12);
  EXPECT_LT(MaxAbs(batch.covariance() - step.covariance()), 1e-14);
  EXPECT_EQ(batch.num_features(), 4);
  const UpdateCounts& rb = out.counts[static_cast<int>(EventKind::kRangeBearing)];
  EXPECT_EQ(rb.initialized, 4);
  EXPECT_EQ(rb.accepted, 36);
  EXPECT_EQ(out.counts[static_cast<int>(EventKind::kGps)].accepted, 10);
  // The last recorded row is the final pose.
  const size_t last = out.t_ns.size() - 1;
  EXPECT_LT(
      (Eigen::Vector3d(out.poses[3 * last], out.poses[3 * last + 1], out.poses[3 * last + 2]) -
       batch.pose())
          .norm(),
      1e-15);
}

// Range-bearing events at one time with different variances are one scan, each with its own
// covariance. Split at the variance change (as before), the second part would count the
// first part's new feature as missed, and with delete_after_misses = 1 delete it.
TEST(EkfSlamRun, ScanWithPerEventVariancesIsOneScanWithEachEventsCovariance) {
  EkfSlamOptions o;
  o.association = Association::kNearestNeighbour;
  o.delete_after_misses = 1;
  o.range_sigma_m = 0.2;
  o.bearing_sigma_rad = 0.02;
  const std::vector<int64_t> t = {0, 0, 0, 100000000, 100000000, 100000000};
  const std::vector<int32_t> kind(6, static_cast<int32_t>(EventKind::kRangeBearing));
  const std::vector<double> values = {5.0,  0.0,  0.0004, 1e-5, 0, 6.0,  1.5,  0.09, 0.0025, 0,
                                      4.0,  -2.0, 0.0,    0.0,  0, 5.02, 0.01, 0.01, 1e-4,   0,
                                      5.95, 1.5,  0.0004, -1.0, 0, 4.05, -2.0, 0.0,  0.004,  0};
  BatchEvents ev;
  ev.t_ns = t.data();
  ev.kind = kind.data();
  ev.values = values.data();
  ev.n = 6;
  EkfSlam batch(o, Pose2::Zero(), Matrix3::Identity() * 1e-4);
  const BatchOutput out = batch.Run(ev);

  EkfSlam step(o, Pose2::Zero(), Matrix3::Identity() * 1e-4);
  for (int s = 0; s < 2; ++s) {
    step.AdvanceTo(t[3 * s]);
    EkfSlam::ObservationRows z(3, 2);
    std::vector<Matrix2> R(3);
    for (int q = 0; q < 3; ++q) {
      const double* v = &values[5 * (3 * s + q)];
      z.row(q) << v[0], v[1];
      R[q] = Eigen::Vector2d(v[2] > 0 ? v[2] : o.range_sigma_m * o.range_sigma_m,
                             v[3] > 0 ? v[3] : o.bearing_sigma_rad * o.bearing_sigma_rad)
                 .asDiagonal();
    }
    step.UpdateRangeBearing(z, nullptr, R);
  }
  EXPECT_EQ(batch.num_features(), 3);
  EXPECT_EQ(batch.feature_ids(), std::vector<int64_t>({0, 1, 2}));
  EXPECT_EQ(batch.state(), step.state());
  EXPECT_EQ(batch.covariance(), step.covariance());
  const UpdateCounts& rb = out.counts[static_cast<int>(EventKind::kRangeBearing)];
  EXPECT_EQ(rb.initialized, 3);
  EXPECT_EQ(rb.accepted, 3);
  EXPECT_EQ(batch.health().deleted_features, 0);
}

TEST(EkfSlamRun, RejectsUnorderedTimesAndBadKinds) {
  EkfSlam f(EkfSlamOptions(), Pose2::Zero(), Matrix3::Zero());
  const int64_t t[2] = {10, 5};
  const int32_t k[2] = {6, 6};
  const double v[10] = {};
  BatchEvents ev;
  ev.t_ns = t;
  ev.kind = k;
  ev.values = v;
  ev.n = 2;
  EXPECT_THROW(f.Run(ev), std::invalid_argument);
  const int32_t bad[2] = {6, 42};
  const int64_t t2[2] = {1, 2};
  ev.t_ns = t2;
  ev.kind = bad;
  EXPECT_THROW(f.Run(ev), std::invalid_argument);
}

// --- sub-maps -------------------------------------------------------------------------------

TEST(EkfSlamSubmap, ResetAndSetStateRoundTrip) {
  EkfSlamOptions o;
  o.estimate_odometry_scale = true;
  EkfSlam f = FilterWithFeatures(o, 5, 51);
  const Eigen::VectorXd x = f.state();
  const Eigen::MatrixXd P = f.covariance();
  const std::vector<int64_t> ids = f.feature_ids();
  f.ResetSubmap();
  EXPECT_EQ(f.num_features(), 0);
  EXPECT_EQ(f.state_dim(), 5);
  EXPECT_EQ(f.pose(), Pose2::Zero());
  EXPECT_EQ(f.pose_covariance(), Matrix3::Zero());
  EXPECT_EQ(MaxAbs(f.covariance().block(0, 3, 3, 2)), 0.0);
  EXPECT_EQ(MaxAbs(f.covariance().block(3, 3, 2, 2) - P.block(3, 3, 2, 2)), 0.0);  // scales kept
  EXPECT_EQ(f.odometry_scale(), x.segment<2>(3));
  f.SetState(x, P, ids, std::vector<bool>(ids.size(), true));
  EXPECT_EQ(f.state(), x);
  EXPECT_LT(MaxAbs(f.covariance() - P), 1e-15);
  EXPECT_EQ(f.feature_ids(), ids);
  EXPECT_THROW(f.SetState(x.head(7), P, ids, std::vector<bool>(ids.size(), true)),
               std::invalid_argument);
  EXPECT_THROW(
      f.SetState(x, P, std::vector<int64_t>({1, 1, 2, 3, 4}), std::vector<bool>(ids.size(), true)),
      std::invalid_argument);
}

TEST(EkfSlamSubmap, GrowingPastCapacityKeepsTheCovariance) {
  EkfSlamOptions o;
  o.association = Association::kKnown;
  EkfSlam f(o, Pose2::Zero(), Matrix3::Identity() * 0.01);
  const Matrix2 R = Eigen::Vector2d(0.01, 0.0001).asDiagonal();
  Eigen::MatrixXd last;
  for (int k = 0; k < 150; ++k) {  // 303 states: several reallocations
    EkfSlam::ObservationRows z(1, 2);
    z << 3.0 + 0.05 * k, 0.04 * k - 3.0;
    const std::vector<int64_t> id = {k};
    if (k > 0) last = f.covariance();
    f.UpdateRangeBearing(z, &id, R);
    if (k > 0) {
      ASSERT_EQ(MaxAbs(f.covariance().topLeftCorner(last.rows(), last.cols()) - last), 0.0) << k;
    }
  }
  EXPECT_EQ(f.num_features(), 150);
}

}  // namespace
}  // namespace cslam
