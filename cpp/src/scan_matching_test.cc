#include "cslam/scan_matching.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "cslam/keyframe_selection.h"
#include "testing/jacobian_check.h"

namespace cslam {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct Segment {
  Point2 a, b;
};

// A 12 m x 8 m room with a pillar and a bay, so every direction of motion is observable.
std::vector<Segment> Room() {
  return {{{0, 0}, {12, 0}},  {{12, 0}, {12, 8}},    {{12, 8}, {0, 8}},    {{0, 8}, {0, 0}},
          {{4, 3}, {5, 3}},   {{5, 3}, {5, 4.5}},    {{5, 4.5}, {4, 4.5}}, {{4, 4.5}, {4, 3}},
          {{8, 8}, {8, 6.5}}, {{8, 6.5}, {10, 6.5}}, {{10, 6.5}, {10, 8}}};
}

// A long featureless corridor along x.
std::vector<Segment> Corridor() { return {{{-50, -1}, {50, -1}}, {{-50, 1}, {50, 1}}}; }

// Ray-cast a 360-beam scan over 360 deg from `pose`; returns the points in the scan frame
// with Gaussian range noise. Beams without a hit are dropped.
Points2 CastScan(const std::vector<Segment>& world, const Pose2& pose, double noise_m,
                 std::mt19937* rng, int beams = 360, double fov_rad = 2 * kPi) {
  std::normal_distribution<double> noise(0.0, noise_m);
  std::vector<Point2> out;
  for (int k = 0; k < beams; ++k) {
    const double bearing = -0.5 * fov_rad + fov_rad * k / beams;
    const Point2 dir(std::cos(pose(2) + bearing), std::sin(pose(2) + bearing));
    double best = std::numeric_limits<double>::infinity();
    for (const Segment& s : world) {
      const Point2 e = s.b - s.a;
      const double den = dir.x() * (-e.y()) - dir.y() * (-e.x());
      if (std::abs(den) < 1e-12) continue;
      const Point2 w = s.a - pose.head<2>();
      const double t = (w.x() * (-e.y()) - w.y() * (-e.x())) / den;
      const double u = (dir.x() * w.y() - dir.y() * w.x()) / den;
      if (t > 0.05 && u >= 0.0 && u <= 1.0) best = std::min(best, t);
    }
    if (!std::isfinite(best) || best > 30.0) continue;
    const double r = best + (noise_m > 0 ? noise(*rng) : 0.0);
    out.emplace_back(r * std::cos(bearing), r * std::sin(bearing));
  }
  Points2 pts(static_cast<Eigen::Index>(out.size()), 2);
  for (std::size_t i = 0; i < out.size(); ++i) pts.row(static_cast<Eigen::Index>(i)) = out[i];
  return pts;
}

// The reference scan as a map in the reference scan's frame.
PointMap MapOf(const Points2& scan) {
  Points2 normals;
  std::vector<std::uint8_t> valid;
  ScanNormals(scan, NormalOptions{}, &normals, &valid);
  std::vector<Eigen::Index> keep;
  for (std::size_t i = 0; i < valid.size(); ++i)
    if (valid[i]) keep.push_back(static_cast<Eigen::Index>(i));
  Points2 p(static_cast<Eigen::Index>(keep.size()), 2), n(p.rows(), 2);
  for (std::size_t i = 0; i < keep.size(); ++i) {
    p.row(static_cast<Eigen::Index>(i)) = scan.row(keep[i]);
    n.row(static_cast<Eigen::Index>(i)) = normals.row(keep[i]);
  }
  return PointMap(p, n, 0.5);
}

double AngleError(double a, double b) { return std::abs(WrapAngle(a - b)); }

TEST(ScanNormals, WallNormalsArePerpendicularAndFaceTheSensor) {
  Points2 wall(21, 2);
  for (int i = 0; i < 21; ++i) wall.row(i) << 3.0, -1.0 + 0.1 * i;
  Points2 normals;
  std::vector<std::uint8_t> valid;
  ScanNormals(wall, NormalOptions{}, &normals, &valid);
  for (int i = 0; i < 21; ++i) {
    ASSERT_TRUE(valid[static_cast<std::size_t>(i)]);
    EXPECT_NEAR(normals(i, 0), -1.0, 1e-9);
    EXPECT_NEAR(normals(i, 1), 0.0, 1e-9);
  }
}

TEST(ScanNormals, IsolatedPointsGetNone) {
  Points2 pts(3, 2);
  pts << 1, 0, 5, 0, 9, 0;
  Points2 normals;
  std::vector<std::uint8_t> valid;
  ScanNormals(pts, NormalOptions{}, &normals, &valid);
  for (auto v : valid) EXPECT_FALSE(v);
}

TEST(PointToLine, JacobianMatchesFiniteDifferencesOfTheRightPerturbation) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  Points2 scan(6, 2), targets(6, 2), normals(6, 2);
  for (int i = 0; i < 6; ++i) {
    scan.row(i) << u(rng), u(rng);
    targets.row(i) << u(rng), u(rng);
    const double a = u(rng);
    normals.row(i) << std::cos(a), std::sin(a);
  }
  const Pose2 pose(0.7, -1.2, 2.9);
  Eigen::Matrix<double, Eigen::Dynamic, 3> J;
  PointToLineResiduals(scan, targets, normals, pose, &J);
  const Eigen::MatrixXd numeric = testing::NumericJacobian(
      [&](const Eigen::VectorXd& d) {
        return Eigen::VectorXd(
            PointToLineResiduals(scan, targets, normals, Compose(pose, Exp(Tangent2(d)))));
      },
      Eigen::Vector3d::Zero());
  EXPECT_LT((numeric - Eigen::MatrixXd(J)).cwiseAbs().maxCoeff(), 1e-7);
}

TEST(MatchScan, RecoversAKnownMotionInARoom) {
  std::mt19937 rng(1);
  const auto world = Room();
  const Pose2 ref_pose(2.0, 2.0, 0.3);
  const Pose2 motion(0.6, -0.25, 0.12);  // the scan's frame in the reference frame
  const Points2 ref = CastScan(world, ref_pose, 0.0, &rng);
  const Points2 scan = CastScan(world, Compose(ref_pose, motion), 0.0, &rng);
  const PointMap map = MapOf(ref);
  const ScanMatch m = MatchScan(map, scan, Pose2(0.45, -0.1, 0.05), IcpOptions{});
  ASSERT_TRUE(m.ok) << m.reason;
  EXPECT_LT((m.pose.head<2>() - motion.head<2>()).norm(), 2e-3);
  EXPECT_LT(AngleError(m.pose(2), motion(2)), 5e-4);
  EXPECT_GT(m.fitness, 0.9);
  // Noise-free: the residual sigma is the floor, and the information is positive definite.
  EXPECT_DOUBLE_EQ(m.sigma_m, IcpOptions{}.min_sigma_m);
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Matrix3>(m.information).eigenvalues()(0), 0.0);
}

TEST(MatchScan, InformationFollowsTheResidualsAndIsConsistent) {
  // Noisy scans: the information must scale with 1 / sigma^2 of the match, and the errors
  // of repeated matches must be of the size the information says (mean NEES near 3).
  const auto world = Room();
  const Pose2 ref_pose(3.0, 5.5, -0.4);
  const Pose2 motion(0.4, 0.2, -0.08);
  double nees = 0.0;
  double sigma = 0.0;
  const int trials = 40;
  for (int k = 0; k < trials; ++k) {
    std::mt19937 rng(100 + k);
    const Points2 ref = CastScan(world, ref_pose, 0.0, &rng, 1440);  // a dense, exact map
    const Points2 scan = CastScan(world, Compose(ref_pose, motion), 0.02, &rng);
    IcpOptions o;
    o.min_correspondence_m = 0.2;
    o.correlated_points = 1.0;  // independent range noise on an exact map
    const ScanMatch m = MatchScan(MapOf(ref), scan, Pose2(0.3, 0.3, 0.0), o);
    ASSERT_TRUE(m.ok);
    const Tangent2 e = Log(Between(m.pose, motion));
    nees += e.dot(m.information * e) / trials;
    sigma += m.sigma_m / trials;
  }
  EXPECT_NEAR(sigma, 0.02, 0.004);
  EXPECT_GT(nees, 1.0);
  EXPECT_LT(nees, 6.0);
}

TEST(MatchScan, CorridorIsSoftAlongItsAxisAndThePriorFillsIt) {
  std::mt19937 rng(2);
  const auto world = Corridor();
  const Points2 ref = CastScan(world, Pose2(0, 0, 0), 0.01, &rng);
  const Points2 scan = CastScan(world, Pose2(0.3, 0.05, 0.02), 0.01, &rng);
  const ScanMatch m = MatchScan(MapOf(ref), scan, Pose2(0.3, 0.0, 0.0), IcpOptions{});
  ASSERT_TRUE(m.ok);
  EXPECT_NEAR(m.pose(1), 0.05, 0.01);
  EXPECT_NEAR(m.pose(2), 0.02, 0.005);
  // The scene does not constrain x: its information is orders of magnitude below y's.
  EXPECT_LT(m.information(0, 0), 1e-3 * m.information(1, 1));
  // With an odometry prior x follows the prior, and its information is mostly the prior's.
  const Matrix3 prior_info = Eigen::Vector3d(100.0, 100.0, 1000.0).asDiagonal();
  const ScanMatch p = MatchScan(MapOf(ref), scan, Pose2(0.3, 0.0, 0.0), IcpOptions{},
                                Pose2(0.28, 0, 0), prior_info);
  ASSERT_TRUE(p.ok);
  EXPECT_NEAR(p.pose(0), 0.28, 0.01);
  EXPECT_GE(p.information(0, 0), 100.0);
  EXPECT_LT(p.information(0, 0) - 100.0, 1e-3 * p.information(1, 1));
}

TEST(MatchScan, APriorWeighsAsItsInformationSaysAgainstTheScan) {
  // A biased odometry prior (3 cm, 30 mrad off, sigmas 4 cm and 20 mrad) against a noisy
  // room scan whose own information is far tighter: the result must be the information-
  // weighted combination, i.e. stay at the scan's answer to a small fraction of the bias.
  std::mt19937 rng(5);
  const auto world = Room();
  const Pose2 ref_pose(2.0, 3.0, 0.2);
  const Pose2 motion(0.3, 0.05, -0.02);
  const Points2 ref = CastScan(world, ref_pose, 0.0, &rng, 1440);
  const Points2 scan = CastScan(world, Compose(ref_pose, motion), 0.02, &rng);
  const PointMap map = MapOf(ref);
  const ScanMatch free = MatchScan(map, scan, motion, IcpOptions{});
  ASSERT_TRUE(free.ok);
  const Pose2 prior(motion(0) + 0.03, motion(1), motion(2) + 0.03);
  const Matrix3 prior_info = Eigen::Vector3d(625.0, 625.0, 2500.0).asDiagonal();
  const ScanMatch m = MatchScan(map, scan, prior, IcpOptions{}, prior, prior_info);
  ASSERT_TRUE(m.ok);
  // The scan's heading information is ~100x the prior's here: the pull is ~1 % of the bias.
  const Matrix3 scan_info = m.information - prior_info;
  ASSERT_GT(scan_info(2, 2), 50.0 * prior_info(2, 2));
  EXPECT_LT(AngleError(m.pose(2), free.pose(2)), 0.1 * 0.03);
  EXPECT_LT(std::abs(m.pose(0) - free.pose(0)), 0.2 * 0.03);
}

TEST(MatchScan, TheResultIsAStationaryPointOfTheHuberObjectiveWithClutter) {
  std::mt19937 rng(21);
  const auto world = Room();
  const Points2 ref = CastScan(world, Pose2(6, 4, 0), 0.01, &rng);
  const PointMap map = MapOf(ref);
  Points2 scan = CastScan(world, Pose2(6.25, 3.85, 0.06), 0.01, &rng);
  // Every eighth point pushed 7-12 cm further along its beam (people, glass): beyond the
  // Huber width, within the association radius, so it enters on the linear branch.
  std::uniform_real_distribution<double> push(0.07, 0.12);
  for (Eigen::Index i = 0; i < scan.rows(); i += 8) {
    const double range = scan.row(i).norm();
    scan.row(i) *= (range + push(rng)) / range;
  }
  const IcpOptions o;
  const ScanMatch m = MatchScan(map, scan, Pose2(6.1, 4.0, 0.0) - Pose2(6, 4, 0), o);
  ASSERT_TRUE(m.ok);
  // At the returned pose, with the association it ends on: the gradient of
  // 0.5 sum rho(r_i^2) in the right-perturbation tangent, psi(r) = r inside the width and
  // a sign(r) outside, vanishes.
  Points2 p(scan.rows(), 2), q(scan.rows(), 2), n(scan.rows(), 2);
  Eigen::Index k = 0;
  int outside = 0;
  const Matrix2 R = Rotation(m.pose(2));
  for (Eigen::Index i = 0; i < scan.rows(); ++i) {
    const Point2 world_p = R * scan.row(i).transpose() + m.pose.head<2>();
    const int j = map.Nearest(world_p, o.min_correspondence_m);
    if (j < 0) continue;
    p.row(k) = scan.row(i);
    q.row(k) = map.points().row(j);
    n.row(k) = map.normals().row(j);
    ++k;
  }
  Eigen::Matrix<double, Eigen::Dynamic, 3> J;
  const Eigen::VectorXd r =
      PointToLineResiduals(p.topRows(k), q.topRows(k), n.topRows(k), m.pose, &J);
  Eigen::Vector3d gradient = Eigen::Vector3d::Zero();
  double scale = 0.0;
  for (Eigen::Index i = 0; i < k; ++i) {
    const double psi = std::abs(r(i)) <= o.huber_m ? r(i) : std::copysign(o.huber_m, r(i));
    outside += std::abs(r(i)) > o.huber_m ? 1 : 0;
    gradient += psi * J.row(i).transpose();
    scale += std::abs(psi) * J.row(i).norm();
  }
  EXPECT_GT(outside, 10);
  // (Plain least squares would leave about a quarter of `scale` here.)
  EXPECT_LT(gradient.norm(), 1e-2 * scale) << gradient.transpose();
  EXPECT_NEAR(m.pose(0), 0.25, 0.02);
  EXPECT_NEAR(m.pose(1), -0.15, 0.02);
  EXPECT_NEAR(m.pose(2), 0.06, 0.005);
}

TEST(MatchScan, TooFewPointsIsAnOutcomeNotAnException) {
  std::mt19937 rng(4);
  const Points2 ref = CastScan(Room(), Pose2(2, 2, 0), 0.0, &rng);
  Points2 far(5, 2);
  far.setConstant(100.0);
  const ScanMatch m = MatchScan(MapOf(ref), far, Pose2::Zero(), IcpOptions{});
  EXPECT_FALSE(m.ok);
  EXPECT_EQ(m.reason, "too few correspondences");
  IcpOptions bad;
  bad.huber_m = 0.0;
  EXPECT_THROW(MatchScan(MapOf(ref), far, Pose2::Zero(), bad), std::invalid_argument);
}

TEST(CorrelativeSearch, FindsAMotionFarOutsideIcpsBasin) {
  std::mt19937 rng(5);
  const auto world = Room();
  const Pose2 ref_pose(2.5, 2.0, 0.2);
  const Pose2 motion(1.3, 0.9, 0.35);
  const Points2 ref = CastScan(world, ref_pose, 0.01, &rng);
  const Points2 scan = CastScan(world, Compose(ref_pose, motion), 0.01, &rng);
  CorrelativeOptions o;
  const CorrelativeResult c = CorrelativeSearch(ref, scan, Pose2::Zero(), o);
  EXPECT_LT((c.pose.head<2>() - motion.head<2>()).norm(), 0.1);
  EXPECT_LT(AngleError(c.pose(2), motion(2)), 0.03);
  EXPECT_GT(c.score, 0.5);
  EXPECT_EQ(c.second_score, 0.0);  // the room has no look-alike pose in the window
  // ICP refines the correlative pose to the exact motion.
  const ScanMatch m = MatchScan(MapOf(ref), scan, c.pose, IcpOptions{});
  ASSERT_TRUE(m.ok);
  EXPECT_LT((m.pose.head<2>() - motion.head<2>()).norm(), 0.01);
}

TEST(CorrelativeSearch, ReportsALookAlikeHypothesisInASymmetricRoom) {
  // A bare square room seen from its centre looks the same turned by 90 deg.
  std::mt19937 rng(6);
  const std::vector<Segment> square = {
      {{-3, -3}, {3, -3}}, {{3, -3}, {3, 3}}, {{3, 3}, {-3, 3}}, {{-3, 3}, {-3, -3}}};
  const Points2 ref = CastScan(square, Pose2(0, 0, 0), 0.005, &rng);
  const Points2 scan = CastScan(square, Pose2(0, 0, 0.05), 0.005, &rng);
  CorrelativeOptions o;
  o.window_theta_rad = 1.7;
  const CorrelativeResult c = CorrelativeSearch(ref, scan, Pose2::Zero(), o);
  EXPECT_GT(c.second_score, 0.9 * c.score);
  EXPECT_GT(AngleError(c.second_pose(2), c.pose(2)), 1.0);
}

TEST(CorrelativeSearch, BranchAndBoundIsExactWhateverTheBlockSize) {
  std::mt19937 rng(7);
  const auto world = Room();
  const Points2 ref = CastScan(world, Pose2(6, 4, 0), 0.02, &rng);
  const Points2 scan = CastScan(world, Pose2(6.4, 3.7, 0.1), 0.02, &rng, 90);
  CorrelativeOptions o;
  o.window_xy_m = 0.6;
  o.window_theta_rad = 0.15;
  o.theta_step_rad = 0.01;
  const CorrelativeResult c = CorrelativeSearch(ref, scan, Pose2::Zero(), o);
  // Smaller blocks prune differently but must reach the same optimum of the fine grid.
  CorrelativeOptions brute = o;
  brute.coarse_factor = 2;
  brute.second_ratio = 0.01;  // and evaluate nearly every block
  const CorrelativeResult b = CorrelativeSearch(ref, scan, Pose2::Zero(), brute);
  EXPECT_NEAR(c.score, b.score, 1e-9);
  EXPECT_LT(c.evaluated, b.evaluated);
}

TEST(CorrelativeSearch, AWideWindowSearchedThroughManyLevelsFindsTheExhaustiveOptimum) {
  std::mt19937 rng(11);
  const auto world = Room();
  const Points2 ref = CastScan(world, Pose2(6, 4, 0), 0.02, &rng);
  const Points2 scan = CastScan(world, Pose2(6.4, 3.7, 0.1), 0.02, &rng, 90);
  CorrelativeOptions o;
  o.window_xy_m = 6.0;  // 121 x 121 fine offsets: five levels of blocks above the finest
  o.window_theta_rad = 0.12;
  o.theta_step_rad = 0.02;
  const Pose2 guess(-2.5, 1.5, 0.0);  // the true motion is (0.4, -0.3, 0.1) from the origin
  const CorrelativeResult c = CorrelativeSearch(ref, scan, guess, o);
  CorrelativeOptions exhaustive = o;
  exhaustive.coarse_factor = 2;
  exhaustive.second_ratio = 1e-6;  // every block whose bound is not zero is scored
  const CorrelativeResult e = CorrelativeSearch(ref, scan, guess, exhaustive);
  EXPECT_NEAR(c.score, e.score, 1e-9);
  EXPECT_NEAR(c.pose(0), 0.4, 0.1);
  EXPECT_NEAR(c.pose(1), -0.3, 0.1);
  EXPECT_NEAR(c.pose(2), 0.1, 0.021);
  EXPECT_LT(c.evaluated * 20, e.evaluated);
}

TEST(KeyframeSelector, DistanceAngleAndTimeEachMakeAKeyframe) {
  KeyframeSelector s(KeyframeOptions{0.5, 0.3, 5.0});
  EXPECT_TRUE(s.Offer(Pose2(0, 0, 0), 0.0));
  EXPECT_FALSE(s.Offer(Pose2(0.3, 0.2, 0.1), 1.0));
  EXPECT_TRUE(s.Offer(Pose2(0.5, 0.0, 0.0), 1.5));
  EXPECT_FALSE(s.Offer(Pose2(0.5, 0.0, 0.25), 2.0));
  EXPECT_TRUE(s.Offer(Pose2(0.5, 0.0, 0.31), 2.5));
  EXPECT_TRUE(s.Offer(Pose2(0.5, 0.0, 0.31), 7.5));
  EXPECT_EQ(s.num_keyframes(), 4);
  EXPECT_THROW(KeyframeSelector(KeyframeOptions{0.0, 0.3, 5.0}), std::invalid_argument);
}

}  // namespace
}  // namespace cslam
