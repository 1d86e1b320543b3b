#include "cslam/submap_fusion.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <map>
#include <random>

#include "testing/jacobian_check.h"

namespace cslam {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using testing::NumericJacobian;

// A random symmetric positive definite matrix of size n with eigenvalues in [lo, hi].
MatrixXd RandomSpd(int n, std::mt19937* rng, double lo = 0.01, double hi = 0.5) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(lo, hi);
  MatrixXd a(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) a(i, j) = g(*rng);
  Eigen::HouseholderQR<MatrixXd> qr(a);
  const MatrixXd q = qr.householderQ();
  VectorXd d(n);
  for (int i = 0; i < n; ++i) d(i) = u(*rng);
  return q * d.asDiagonal() * q.transpose();
}

LocalMap MakeLocalMap(int vehicle, const Pose2& pose, const std::vector<Point2>& feats,
                      const std::vector<std::int64_t>& ids, const MatrixXd& cov) {
  LocalMap lm;
  lm.vehicle_id = vehicle;
  lm.pose = pose;
  lm.feature_ids = ids;
  lm.features_m.resize(2, static_cast<Eigen::Index>(feats.size()));
  for (size_t k = 0; k < feats.size(); ++k) lm.features_m.col(k) = feats[k];
  lm.covariance = cov;
  return lm;
}

VectorXd LocalStateOf(const LocalMap& lm) {
  VectorXd x(3 + 2 * lm.num_features());
  x.head<3>() = lm.pose;
  for (int k = 0; k < lm.num_features(); ++k) x.segment<2>(3 + 2 * k) = lm.features_m.col(k);
  return x;
}

TEST(TransformLocalState, JacobiansMatchFiniteDifferences) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-20.0, 20.0);
  std::uniform_real_distribution<double> a(-3.1, 3.1);
  for (int trial = 0; trial < 20; ++trial) {
    const Pose2 origin(u(rng), u(rng), a(rng));
    VectorXd local(3 + 2 * 4);
    for (int i = 0; i < local.size(); ++i) local(i) = u(rng);
    local(2) = a(rng);
    MatrixXd J_o, J_l;
    TransformLocalState(origin, local, &J_o, &J_l);
    const MatrixXd num_o = NumericJacobian(
        [&](const VectorXd& o) { return TransformLocalState(o, local); }, origin, {2});
    const MatrixXd num_l = NumericJacobian(
        [&](const VectorXd& l) { return TransformLocalState(origin, l); }, local, {2});
    EXPECT_LT((J_o - num_o).cwiseAbs().maxCoeff(), 1e-6);
    EXPECT_LT((J_l - num_l).cwiseAbs().maxCoeff(), 1e-6);
  }
}

TEST(TransformLocalState, RejectsMalformedState) {
  EXPECT_THROW(TransformLocalState(Pose2::Zero(), VectorXd::Zero(4)), std::invalid_argument);
  EXPECT_THROW(TransformLocalState(Pose2::Zero(), VectorXd::Zero(2)), std::invalid_argument);
}

TEST(SubmapFusion, VehicleGlobalPoseIsFirstOrderPropagation) {
  std::mt19937 rng(5);
  SubmapFusion fusion;
  const Matrix3 p_o = RandomSpd(3, &rng);
  fusion.AddVehicle(7, Pose2(3.0, -2.0, 0.7), p_o);
  const LocalMap lm = MakeLocalMap(7, Pose2(4.0, 1.0, -0.4), {}, {}, RandomSpd(3, &rng));
  const GlobalPose g = fusion.VehicleGlobalPose(lm);
  Matrix3 J_o, J_x;
  const Pose2 expected = Compose(Pose2(3.0, -2.0, 0.7), lm.pose, &J_o, &J_x);
  EXPECT_LT((g.pose - expected).norm(), 1e-12);
  const Matrix3 num_o =
      NumericJacobian([&](const VectorXd& o) { return VectorXd(Compose(o, lm.pose)); },
                      VectorXd(Pose2(3.0, -2.0, 0.7)), {2});
  const Matrix3 num_x = NumericJacobian(
      [&](const VectorXd& x) { return VectorXd(Compose(Pose2(3.0, -2.0, 0.7), x)); },
      VectorXd(lm.pose), {2});
  const Matrix3 expected_cov =
      num_o * p_o * num_o.transpose() + num_x * lm.covariance * num_x.transpose();
  EXPECT_LT((g.covariance - expected_cov).cwiseAbs().maxCoeff(), 1e-6);
}

// With no feature in common, fusion is the transformation alone: the new state is
// [fused poses; global features; o (+) local features] and P' = J P_ism J^T, here formed
// densely as the reference for the block-wise assembly.
TEST(SubmapFusion, NoDuplicatesEqualsTransformationAlone) {
  std::mt19937 rng(11);
  SubmapFusion fusion;
  const Pose2 o1(1.0, 2.0, 0.3), o2(-5.0, 4.0, -2.0);
  fusion.AddVehicle(1, o1, RandomSpd(3, &rng));
  fusion.AddVehicle(2, o2, RandomSpd(3, &rng));
  // First fusion populates the map with vehicle 1's features 10, 11.
  fusion.Fuse({MakeLocalMap(1, Pose2(2.0, 0.5, 0.2), {Point2(3, 1), Point2(5, -2)}, {10, 11},
                            RandomSpd(7, &rng))});
  const VectorXd xg = fusion.state();
  const MatrixXd pg = fusion.covariance();
  const LocalMap l1 =
      MakeLocalMap(1, Pose2(1.0, 1.0, -0.3), {Point2(2, 2)}, {12}, RandomSpd(5, &rng));
  const LocalMap l2 = MakeLocalMap(2, Pose2(0.5, -1.0, 1.0), {Point2(-1, 3), Point2(4, 4)},
                                   {13, 14}, RandomSpd(7, &rng));
  const FusionSummary s = fusion.Fuse({l1, l2});
  EXPECT_EQ(s.duplicates_found, 0);
  EXPECT_EQ(s.features_added, 3);
  EXPECT_EQ(s.global_features, 5);

  // Dense reference: aggregated [X_G; X_L1; X_L2], J with identity on X_G.
  const int ng = static_cast<int>(xg.size());
  const int n1 = 5, n2 = 7, n = ng + n1 + n2;
  MatrixXd p_ism = MatrixXd::Zero(n, n);
  p_ism.topLeftCorner(ng, ng) = pg;
  p_ism.block(ng, ng, n1, n1) = l1.covariance;
  p_ism.block(ng + n1, ng + n1, n2, n2) = l2.covariance;
  MatrixXd J = MatrixXd::Zero(n, n);
  J.topLeftCorner(ng, ng).setIdentity();
  MatrixXd J_o1, J_l1, J_o2, J_l2;
  const VectorXd y1 = TransformLocalState(xg.segment<3>(0), LocalStateOf(l1), &J_o1, &J_l1);
  const VectorXd y2 = TransformLocalState(xg.segment<3>(3), LocalStateOf(l2), &J_o2, &J_l2);
  J.block(ng, 0, n1, 3) = J_o1;
  J.block(ng, ng, n1, n1) = J_l1;
  J.block(ng + n1, 3, n2, 3) = J_o2;
  J.block(ng + n1, ng + n1, n2, n2) = J_l2;
  const MatrixXd p_t = J * p_ism * J.transpose();
  VectorXd y(n);
  y << xg, y1, y2;
  // Kept: pose of L1 (ng..), pose of L2, global features, new features.
  std::vector<int> kept = {ng, ng + 1, ng + 2, ng + n1, ng + n1 + 1, ng + n1 + 2};
  for (int i = 6; i < ng; ++i) kept.push_back(i);
  for (int i = ng + 3; i < ng + n1; ++i) kept.push_back(i);
  for (int i = ng + n1 + 3; i < n; ++i) kept.push_back(i);
  ASSERT_EQ(static_cast<int>(kept.size()), static_cast<int>(fusion.state().size()));
  for (size_t r = 0; r < kept.size(); ++r) {
    EXPECT_NEAR(fusion.state()(r), r == 2 || r == 5 ? WrapAngle(y(kept[r])) : y(kept[r]), 1e-12);
    for (size_t c = 0; c < kept.size(); ++c) {
      EXPECT_NEAR(fusion.covariance()(r, c), p_t(kept[r], kept[c]), 1e-12);
    }
  }
  EXPECT_EQ(fusion.feature_ids(), (std::vector<std::int64_t>{10, 11, 12, 13, 14}));
}

// Linear-Gaussian SLAM with positions only (yaw held at 0 with zero variance, so composition
// is linear): motion x += u + w, measurement z = m - x + v. Used both as the local filter and
// as the centralized filter that sees every vehicle.
class LinearSlam {
 public:
  LinearSlam(const std::vector<Pose2>& poses, const std::vector<Matrix3>& covs, double q, double r)
      : num_poses_(static_cast<int>(poses.size())), q_(q), r_(r) {
    x_ = VectorXd::Zero(3 * num_poses_);
    p_ = MatrixXd::Zero(3 * num_poses_, 3 * num_poses_);
    for (int i = 0; i < num_poses_; ++i) {
      x_.segment<3>(3 * i) = poses[i];
      p_.block<3, 3>(3 * i, 3 * i) = covs[i];
    }
  }
  void Predict(int v, const Eigen::Vector2d& u) {
    x_.segment<2>(3 * v) += u;
    p_.block<2, 2>(3 * v, 3 * v) += q_ * Matrix2::Identity();
  }
  void Observe(int v, std::int64_t id, const Eigen::Vector2d& z) {
    const int pv = 3 * v;
    if (!index_.count(id)) {
      const int n = static_cast<int>(x_.size());
      x_.conservativeResize(n + 2);
      x_.segment<2>(n) = x_.segment<2>(pv) + z;
      MatrixXd p = MatrixXd::Zero(n + 2, n + 2);
      p.topLeftCorner(n, n) = p_;
      p.block(n, 0, 2, n) = p_.middleRows(pv, 2);
      p.block(0, n, n, 2) = p_.middleCols(pv, 2);
      p.block<2, 2>(n, n) = p_.block<2, 2>(pv, pv) + r_ * Matrix2::Identity();
      p_ = p;
      index_[id] = n;
      ids_.push_back(id);
      return;
    }
    const int pm = index_[id];
    MatrixXd H = MatrixXd::Zero(2, x_.size());
    H.block<2, 2>(0, pm).setIdentity();
    H.block<2, 2>(0, pv) = -Matrix2::Identity();
    const Eigen::Vector2d nu = z - (x_.segment<2>(pm) - x_.segment<2>(pv));
    const Matrix2 S = H * p_ * H.transpose() + r_ * Matrix2::Identity();
    const MatrixXd K = p_ * H.transpose() * S.inverse();
    x_ += K * nu;
    p_ = p_ - K * S * K.transpose();
    p_ = 0.5 * (p_ + p_.transpose()).eval();
  }
  LocalMap AsLocalMap(int vehicle_id) const {
    LocalMap lm;
    lm.vehicle_id = vehicle_id;
    lm.pose = x_.head<3>();
    lm.feature_ids = ids_;
    lm.features_m.resize(2, static_cast<Eigen::Index>(ids_.size()));
    for (size_t k = 0; k < ids_.size(); ++k) lm.features_m.col(k) = x_.segment<2>(3 + 2 * k);
    lm.covariance = p_;
    return lm;
  }
  const VectorXd& x() const { return x_; }
  const MatrixXd& p() const { return p_; }
  int FeatureIndex(std::int64_t id) const { return index_.at(id); }

 private:
  int num_poses_;
  double q_, r_;
  VectorXd x_;
  MatrixXd p_;
  std::map<std::int64_t, int> index_;
  std::vector<std::int64_t> ids_;
};

TEST(SubmapFusion, LinearGaussianAllSharedEqualsCentralizedFilter) {
  const double q = 0.02, r = 0.05;
  const std::vector<Pose2> starts = {Pose2(0, 0, 0), Pose2(10, 5, 0)};
  Matrix3 p0 = Matrix3::Zero();
  p0(0, 0) = 0.3;
  p0(1, 1) = 0.2;
  p0(0, 1) = p0(1, 0) = 0.05;
  LinearSlam central(starts, {p0, p0}, q, r);
  SubmapFusion fusion;
  fusion.AddVehicle(1, starts[0], p0);
  fusion.AddVehicle(2, starts[1], p0);
  const Matrix3 zero = Matrix3::Zero();
  std::vector<LinearSlam> local(2, LinearSlam({Pose2::Zero()}, {zero}, q, r));

  std::mt19937 rng(17);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Point2> truth_m;
  for (int k = 0; k < 6; ++k) truth_m.emplace_back(3.0 * k - 2.0, 8.0 * (k % 2) - 1.0);
  std::vector<Point2> truth_x = {starts[0].head<2>(), starts[1].head<2>()};
  int fusions = 0;
  for (int step = 1; step <= 30; ++step) {
    for (int v = 0; v < 2; ++v) {
      const Eigen::Vector2d u(0.4 * (v == 0 ? 1 : -1), 0.1);
      truth_x[v] += u + std::sqrt(q) * Eigen::Vector2d(g(rng), g(rng));
      central.Predict(v, u);
      local[v].Predict(0, u);
      for (int k = 0; k < 6; ++k) {
        const Eigen::Vector2d z =
            truth_m[k] - truth_x[v] + std::sqrt(r) * Eigen::Vector2d(g(rng), g(rng));
        central.Observe(v, k, z);
        local[v].Observe(0, k, z);
      }
    }
    if (step % 10 == 0) {
      const FusionSummary s = fusion.Fuse({local[0].AsLocalMap(1), local[1].AsLocalMap(2)});
      EXPECT_EQ(s.duplicates_found, fusions == 0 ? 6 : 12);
      ++fusions;
      for (auto& l : local) l = LinearSlam({Pose2::Zero()}, {zero}, q, r);
    }
  }
  ASSERT_EQ(fusion.num_features(), 6);
  // Compare [x1, x2, m_0..m_5] in both filters.
  std::vector<int> ci = {0, 1, 2, 3, 4, 5};
  std::vector<int> fi = {0, 1, 2, 3, 4, 5};
  for (int k = 0; k < 6; ++k) {
    const auto& ids = fusion.feature_ids();
    const int slot = static_cast<int>(std::find(ids.begin(), ids.end(), k) - ids.begin());
    ci.push_back(central.FeatureIndex(k));
    ci.push_back(central.FeatureIndex(k) + 1);
    fi.push_back(fusion.FeatureIndex(slot));
    fi.push_back(fusion.FeatureIndex(slot) + 1);
  }
  double max_dx = 0.0, max_dp = 0.0;
  for (size_t a = 0; a < ci.size(); ++a) {
    max_dx = std::max(max_dx, std::abs(central.x()(ci[a]) - fusion.state()(fi[a])));
    for (size_t b = 0; b < ci.size(); ++b) {
      max_dp =
          std::max(max_dp, std::abs(central.p()(ci[a], ci[b]) - fusion.covariance()(fi[a], fi[b])));
    }
  }
  EXPECT_LT(max_dx, 1e-9);
  EXPECT_LT(max_dp, 1e-9);
}

// Nonlinear case with many duplicates: no variance grows, P_before - P_after is PSD, and the
// update matches the dense textbook formula K = P C^T (C P C^T)^-1.
TEST(SubmapFusion, ConstraintUpdateShrinksCovarianceAndMatchesDenseFormula) {
  std::mt19937 rng(23);
  std::normal_distribution<double> g(0.0, 1.0);
  FusionOptions options;
  options.check_psd = true;
  SubmapFusion fusion(options);
  const Pose2 o1(2.0, -1.0, 0.4);
  fusion.AddVehicle(1, o1, 0.05 * Matrix3::Identity());
  std::vector<Point2> world;
  for (int k = 0; k < 8; ++k) world.emplace_back(4.0 * g(rng), 4.0 * g(rng));
  // First sub-map: features 0..5 in L1.
  std::vector<Point2> f1;
  std::vector<std::int64_t> id1;
  for (int k = 0; k < 6; ++k) {
    f1.push_back(InverseTransformPoint(o1, world[k]));
    id1.push_back(k);
  }
  fusion.Fuse({MakeLocalMap(1, Pose2(1, 0, 0.1), f1, id1, RandomSpd(15, &rng, 0.01, 0.1))});
  const VectorXd xg = fusion.state();
  const MatrixXd pg = fusion.covariance();
  // Second sub-map sees 2..7: four duplicates, two new.
  const Pose2 o_now = fusion.state().head<3>();
  std::vector<Point2> f2;
  std::vector<std::int64_t> id2;
  for (int k = 2; k < 8; ++k) {
    f2.push_back(InverseTransformPoint(o_now, world[k]) + 0.05 * Point2(g(rng), g(rng)));
    id2.push_back(k);
  }
  const LocalMap l2 = MakeLocalMap(1, Pose2(0.5, 0.5, -0.2), f2, id2, RandomSpd(15, &rng));
  const FusionSummary s = fusion.Fuse({l2});
  EXPECT_EQ(s.duplicates_found, 4);
  EXPECT_EQ(s.features_added, 2);
  EXPECT_TRUE(s.psd_ok);
  EXPECT_GT(s.trace_reduction, 0.0);
  ASSERT_EQ(s.position_trace_before_m2.size(), 1u);
  EXPECT_LT(s.position_trace_after_m2[0], s.position_trace_before_m2[0]);

  // Dense reference.
  const int ng = static_cast<int>(xg.size()), nl = 15, n = ng + nl;
  MatrixXd J = MatrixXd::Zero(n, n), p_ism = MatrixXd::Zero(n, n);
  J.topLeftCorner(ng, ng).setIdentity();
  MatrixXd J_o, J_l;
  const VectorXd yl = TransformLocalState(xg.head<3>(), LocalStateOf(l2), &J_o, &J_l);
  J.block(ng, 0, nl, 3) = J_o;
  J.block(ng, ng, nl, nl) = J_l;
  p_ism.topLeftCorner(ng, ng) = pg;
  p_ism.bottomRightCorner(nl, nl) = l2.covariance;
  const MatrixXd P = J * p_ism * J.transpose();
  VectorXd y(n);
  y << xg, yl;
  MatrixXd C = MatrixXd::Zero(8, n);
  for (int k = 0; k < 4; ++k) {
    C.block<2, 2>(2 * k, ng + 3 + 2 * k).setIdentity();            // local feature 2 + k
    C.block<2, 2>(2 * k, 3 + 2 * (k + 2)) = -Matrix2::Identity();  // global feature 2 + k
  }
  const MatrixXd K = P * C.transpose() * (C * P * C.transpose()).inverse();
  const VectorXd y_plus = y - K * (C * y);
  const MatrixXd P_plus = P - K * C * P;
  std::vector<int> kept = {ng, ng + 1, ng + 2};
  for (int i = 3; i < ng; ++i) kept.push_back(i);
  for (int i = ng + 3 + 8; i < n; ++i) kept.push_back(i);
  ASSERT_EQ(static_cast<int>(kept.size()), static_cast<int>(fusion.state().size()));
  MatrixXd before(kept.size(), kept.size()), after(kept.size(), kept.size());
  for (size_t r = 0; r < kept.size(); ++r) {
    if (r != 2) {
      EXPECT_NEAR(fusion.state()(r), y_plus(kept[r]), 1e-9);
    }
    for (size_t c = 0; c < kept.size(); ++c) {
      EXPECT_NEAR(fusion.covariance()(r, c), P_plus(kept[r], kept[c]), 1e-9);
      before(r, c) = P(kept[r], kept[c]);
      after(r, c) = fusion.covariance()(r, c);
    }
  }
  Eigen::SelfAdjointEigenSolver<MatrixXd> es(before - after);
  EXPECT_GT(es.eigenvalues().minCoeff(), -1e-9);
  for (Eigen::Index i = 0; i < after.rows(); ++i) EXPECT_LE(after(i, i), before(i, i) + 1e-12);
}

// Unlabelled features in clutter: a gate alone finds several candidates for some features,
// JCBB must pick the jointly consistent set (the true duplicates).
TEST(SubmapFusion, GatedAssociationUsesJcbbWhenCandidatesCompete) {
  FusionOptions options;
  options.association = FusionOptions::Association::kGated;
  SubmapFusion fusion(options);
  fusion.AddVehicle(1, Pose2(0, 0, 0), Matrix3::Zero());
  Matrix3 p_o2 = Matrix3::Zero();
  p_o2.diagonal() << 0.1, 0.1, 1e-4;
  fusion.AddVehicle(2, Pose2(0, 0, 0), p_o2);
  // Global map: a grid of features 1.5 m apart, well known.
  std::vector<Point2> grid;
  std::vector<std::int64_t> none;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 3; ++j) {
      grid.emplace_back(1.5 * i, 1.5 * j);
      none.push_back(-1);
    }
  const int ng = static_cast<int>(grid.size());
  MatrixXd p1 = 1e-4 * MatrixXd::Identity(3 + 2 * ng, 3 + 2 * ng);
  p1.topLeftCorner<3, 3>().setZero();
  fusion.Fuse({MakeLocalMap(1, Pose2::Zero(), grid, none, p1)});
  ASSERT_EQ(fusion.num_features(), ng);
  // Vehicle 2 truly started at (0.6, 0) but its stored origin is (0, 0): each of its
  // features lands 0.6 m from its twin and 0.9 m from the neighbour on the -x side, and both
  // pass the gate; jointly only the common shift to the twins fits all twelve.
  const Point2 o2_true(0.6, 0.0);
  std::vector<Point2> seen;
  std::vector<std::int64_t> ids;
  for (int k = 0; k < ng; ++k) {
    seen.push_back(grid[k] - o2_true);
    ids.push_back(-1);
  }
  MatrixXd pl = 0.01 * MatrixXd::Identity(3 + 2 * ng, 3 + 2 * ng);
  const FusionSummary s = fusion.Fuse({MakeLocalMap(2, Pose2::Zero(), seen, ids, pl)});
  EXPECT_EQ(s.duplicates_found, ng);
  EXPECT_EQ(s.features_added, 0);
  EXPECT_GT(s.jcbb_nodes, 0);
  // The fused pose of vehicle 2 recovers its true start.
  EXPECT_NEAR(fusion.state()(3), 0.6, 0.05);
}

TEST(SubmapFusion, UnambiguousPairsMustBeJointlyCompatible) {
  // The demo's case: a vehicle whose origin is uncertain (0.45 m per axis after a DVL
  // dropout) brings a buoy 0.1 m from the mapped buoy and a spurious corner 0.7 m from the
  // mapped corner. Each pair alone passes the gate and has one candidate; together they
  // disagree on the origin by 0.6 m while the local map knows its geometry to 3 cm.
  FusionOptions options;
  options.association = FusionOptions::Association::kGated;
  SubmapFusion fusion(options);
  fusion.AddVehicle(1, Pose2(0, 0, 0), Matrix3::Zero());
  Matrix3 p_o2 = Matrix3::Zero();
  p_o2.diagonal() << 0.2, 0.2, 1e-6;
  fusion.AddVehicle(2, Pose2(0, 0, 0), p_o2);
  const std::vector<Point2> mapped = {Point2(10, 0), Point2(0, 10)};
  MatrixXd p1 = 1e-4 * MatrixXd::Identity(7, 7);
  p1.topLeftCorner<3, 3>().setZero();
  fusion.Fuse({MakeLocalMap(1, Pose2::Zero(), mapped, {-1, -1}, p1)});
  ASSERT_EQ(fusion.num_features(), 2);
  const std::vector<Point2> seen = {Point2(10.1, 0), Point2(0.7, 10)};
  MatrixXd pl = 1e-3 * MatrixXd::Identity(7, 7);
  for (int k = 0; k < 2; ++k) {
    const Point2 d = mapped[k] + Point2(0.0, 0.0) - seen[k];
    // Alone, each pair is inside the 99.9 % gate.
    EXPECT_LT(d.squaredNorm() / (0.2 + 1e-3 + 1e-4), 13.82);
  }
  const FusionSummary s = fusion.Fuse({MakeLocalMap(2, Pose2::Zero(), seen, {-1, -1}, pl)});
  EXPECT_EQ(s.duplicates_found, 1);
  EXPECT_EQ(s.features_added, 1);
  EXPECT_EQ(fusion.num_features(), 3);
  // The buoy (the smaller joint chi2) is kept: vehicle 2's origin moves by -0.1 m in x.
  EXPECT_NEAR(fusion.state()(3), -0.1, 0.01);
  EXPECT_NEAR(fusion.state()(4), 0.0, 0.01);
}

TEST(SubmapFusion, FeatureNewToTheMapSeenByTwoVehiclesIsKeptOnce) {
  SubmapFusion fusion;
  fusion.AddVehicle(1, Pose2(0, 0, 0), 0.01 * Matrix3::Identity());
  fusion.AddVehicle(2, Pose2(5, 0, 0), 0.01 * Matrix3::Identity());
  const MatrixXd p = 0.02 * MatrixXd::Identity(5, 5);
  const FusionSummary s = fusion.Fuse({MakeLocalMap(1, Pose2::Zero(), {Point2(3, 1)}, {42}, p),
                                       MakeLocalMap(2, Pose2::Zero(), {Point2(-2, 1)}, {42}, p)});
  EXPECT_EQ(s.duplicates_found, 1);
  EXPECT_EQ(s.features_added, 1);
  EXPECT_EQ(fusion.num_features(), 1);
  EXPECT_NEAR(fusion.state()(fusion.FeatureIndex(0)), 3.0, 1e-9);
}

TEST(SubmapFusion, KnownIdPairFarOutsideTheGateIsRejectedWhenAsked) {
  FusionOptions options;
  options.known_id_reject_chi2 = 30.0;
  SubmapFusion fusion(options);
  fusion.AddVehicle(1, Pose2(0, 0, 0), Matrix3::Zero());
  const MatrixXd p = 0.01 * MatrixXd::Identity(5, 5);
  fusion.Fuse({MakeLocalMap(1, Pose2::Zero(), {Point2(3, 1)}, {5}, p)});
  const FusionSummary s = fusion.Fuse({MakeLocalMap(1, Pose2::Zero(), {Point2(30, 1)}, {5}, p)});
  EXPECT_EQ(s.known_id_rejected, 1);
  EXPECT_EQ(s.duplicates_found, 0);
  EXPECT_EQ(fusion.num_features(), 1);
  EXPECT_NEAR(fusion.state()(fusion.FeatureIndex(0)), 3.0, 1e-12);
}

TEST(SubmapFusion, RejectionAppliesOnlyFromTheGivenLabelAndMarginalizationDropsFeatures) {
  FusionOptions options;
  options.known_id_reject_chi2 = 30.0;
  options.known_id_reject_min_label = 1000;
  SubmapFusion fusion(options);
  fusion.AddVehicle(1, Pose2(0, 0, 0), Matrix3::Zero());
  const MatrixXd p = 0.01 * MatrixXd::Identity(7, 7);
  fusion.Fuse({MakeLocalMap(1, Pose2::Zero(), {Point2(3, 1), Point2(8, 2)}, {5, 1005}, p)});
  const MatrixXd before = fusion.covariance();
  const FusionSummary s =
      fusion.Fuse({MakeLocalMap(1, Pose2::Zero(), {Point2(30, 1), Point2(30, 2)}, {5, 1005}, p)});
  EXPECT_EQ(s.known_id_rejected, 1);  // label 1005 refused, label 5 trusted
  EXPECT_EQ(s.duplicates_found, 1);
  EXPECT_EQ(s.features_added, 0);  // the refused feature is dropped, not added
  ASSERT_EQ(fusion.num_features(), 2);
  const VectorXd x = fusion.state();
  const MatrixXd pf = fusion.covariance();
  EXPECT_EQ(fusion.MarginalizeFeatures({1005, 77}), 1);
  ASSERT_EQ(fusion.num_features(), 1);
  EXPECT_EQ(fusion.feature_ids()[0], 5);
  EXPECT_TRUE(fusion.state().isApprox(x.head(5)));
  EXPECT_TRUE(fusion.covariance().isApprox(pf.topLeftCorner(5, 5)));
}

TEST(SubmapFusion, MisuseThrows) {
  SubmapFusion fusion;
  fusion.AddVehicle(1, Pose2::Zero(), Matrix3::Zero());
  EXPECT_THROW(fusion.AddVehicle(1, Pose2::Zero(), Matrix3::Zero()), std::invalid_argument);
  EXPECT_THROW(fusion.Fuse({}), std::invalid_argument);
  LocalMap bad = MakeLocalMap(1, Pose2::Zero(), {Point2(1, 1)}, {1}, MatrixXd::Zero(3, 3));
  EXPECT_THROW(fusion.Fuse({bad}), std::invalid_argument);
  LocalMap unknown = MakeLocalMap(9, Pose2::Zero(), {}, {}, MatrixXd::Zero(3, 3));
  EXPECT_THROW(fusion.Fuse({unknown}), std::invalid_argument);
  const LocalMap ok = MakeLocalMap(1, Pose2::Zero(), {}, {}, MatrixXd::Zero(3, 3));
  EXPECT_THROW(fusion.Fuse({ok, ok}), std::invalid_argument);
  FusionOptions o;
  o.gate_chi2 = -1;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  EXPECT_THROW(SubmapFusion{o}, std::invalid_argument);
}

TEST(FusionPolicy, EachTriggerFiresAlone) {
  FusionPolicy none;
  EXPECT_FALSE(none.Due(1'000'000'000'000, 0, 1e6, 1000));
  FusionPolicy timed;
  timed.every_ns = 5'000'000'000;
  EXPECT_FALSE(timed.Due(4'999'999'999, 0, 0.0, 0));
  EXPECT_TRUE(timed.Due(5'000'000'000, 0, 0.0, 0));
  FusionPolicy dist;
  dist.every_distance_m = 20.0;
  EXPECT_FALSE(dist.Due(0, 0, 19.9, 0));
  EXPECT_TRUE(dist.Due(0, 0, 20.0, 0));
  FusionPolicy feats;
  feats.every_features = 10;
  EXPECT_FALSE(feats.Due(0, 0, 0.0, 9));
  EXPECT_TRUE(feats.Due(0, 0, 0.0, 10));
  FusionPolicy bad;
  bad.every_distance_m = -1.0;
  EXPECT_THROW(bad.validate(), std::invalid_argument);
}

}  // namespace
}  // namespace cslam
