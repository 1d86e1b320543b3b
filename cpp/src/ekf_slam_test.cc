// EKF-SLAM unit tests: the filter's linearizations against finite differences, the sparse
// update against a dense textbook EKF, the linear-Gaussian case against a hand-written
// Kalman filter, multi-rate inputs, feature management, the batch entry point, sub-maps.
#include "cslam/ekf_slam.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <cmath>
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
