#include "cslam/laser_features.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "testing/jacobian_check.h"

namespace cslam {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kNoEcho = std::numeric_limits<double>::infinity();

// A simulated world of line segments and circles, ray-cast from the sensor at the origin.
struct World {
  std::vector<std::pair<Point2, Point2>> segments;
  std::vector<std::pair<Point2, double>> circles;  // centre, radius

  void AddRectangle(const Point2& centre, double length, double width, double yaw) {
    const std::vector<Point2> corners = Corners(centre, length, width, yaw);
    for (int i = 0; i < 4; ++i) segments.emplace_back(corners[i], corners[(i + 1) % 4]);
  }

  static std::vector<Point2> Corners(const Point2& centre, double length, double width,
                                     double yaw) {
    const Matrix2 R = Rotation(yaw);
    return {centre + R * Point2(0.5 * length, 0.5 * width),
            centre + R * Point2(-0.5 * length, 0.5 * width),
            centre + R * Point2(-0.5 * length, -0.5 * width),
            centre + R * Point2(0.5 * length, -0.5 * width)};
  }

  double Cast(double angle) const {
    const Point2 u(std::cos(angle), std::sin(angle));
    double best = kNoEcho;
    for (const auto& [a, b] : segments) {
      // Solve t u = a + s (b - a), t > 0, s in [0, 1].
      const Point2 e = b - a;
      const double den = u.x() * (-e.y()) - u.y() * (-e.x());
      if (std::abs(den) < 1e-12) continue;
      const double t = (a.x() * (-e.y()) - a.y() * (-e.x())) / den;
      const double s = (u.x() * a.y() - u.y() * a.x()) / den;
      if (t > 0.0 && s >= 0.0 && s <= 1.0) best = std::min(best, t);
    }
    for (const auto& [c, radius] : circles) {
      const double b = u.dot(c);
      const double disc = b * b - (c.squaredNorm() - radius * radius);
      if (disc < 0.0) continue;
      const double t = b - std::sqrt(disc);
      if (t > 0.0) best = std::min(best, t);
    }
    return best;
  }
};

struct Scan {
  Eigen::VectorXd ranges;
  Eigen::VectorXd angles;
};

Scan Simulate(const World& world, double sigma_r, std::mt19937* rng, double fov_deg = 270.0,
              double step_deg = 0.5, double max_range = 80.0) {
  const int n = static_cast<int>(std::round(fov_deg / step_deg)) + 1;
  Scan scan{Eigen::VectorXd(n), Eigen::VectorXd(n)};
  std::normal_distribution<double> noise(0.0, sigma_r);
  for (int i = 0; i < n; ++i) {
    const double angle = (-0.5 * fov_deg + step_deg * i) * kPi / 180.0;
    scan.angles(i) = angle;
    const double r = world.Cast(angle);
    scan.ranges(i) = (std::isfinite(r) && r < max_range) ? r + (rng ? noise(*rng) : 0.0) : kNoEcho;
  }
  return scan;
}

std::vector<LaserFeature> OfKind(const LaserFeatureSummary& s, LaserFeatureKind kind) {
  std::vector<LaserFeature> out;
  for (const LaserFeature& f : s.features) {
    if (f.kind == kind) out.push_back(f);
  }
  return out;
}

// A barge 20 m x 6 m, 15 m ahead and to the left, yawed so that two faces are visible.
World Barge() {
  World w;
  w.AddRectangle(Point2(18.0, 6.0), 20.0, 6.0, -0.4);
  return w;
}

TEST(LaserFeatures, NoiseFreeBargeGivesItsVisibleCornerExactly) {
  const World world = Barge();
  const std::vector<Point2> corners = World::Corners(Point2(18.0, 6.0), 20.0, 6.0, -0.4);
  const Scan scan = Simulate(world, 0.0, nullptr);
  const LaserFeatureSummary s = ExtractLaserFeatures(scan.ranges, scan.angles);
  ASSERT_EQ(s.clusters.size(), 1u);
  ASSERT_EQ(s.lines.size(), 2u);
  const std::vector<LaserFeature> found = OfKind(s, LaserFeatureKind::kCorner);
  ASSERT_EQ(found.size(), 1u);
  // The corner facing the sensor is the one at (-L/2, -W/2) in the barge frame.
  EXPECT_NEAR((found[0].position_m - corners[2]).norm(), 0.0, 1e-9);
  EXPECT_NEAR(found[0].corner_angle_rad, 0.5 * kPi, 1e-9);
  EXPECT_NEAR(found[0].range_m, corners[2].norm(), 1e-9);
  EXPECT_NEAR(found[0].bearing_rad, std::atan2(corners[2].y(), corners[2].x()), 1e-9);
  EXPECT_TRUE(OfKind(s, LaserFeatureKind::kPoint).empty());
}

TEST(LaserFeatures, BuoyCentreCorrectedForVisibleSurface) {
  World world;
  const Point2 centre(12.0, -5.0);
  const double radius = 0.5;
  world.circles.emplace_back(centre, radius);
  const Scan scan = Simulate(world, 0.0, nullptr, 270.0, 0.25);
  const LaserFeatureSummary s = ExtractLaserFeatures(scan.ranges, scan.angles);
  const std::vector<LaserFeature> points = OfKind(s, LaserFeatureKind::kPoint);
  ASSERT_EQ(points.size(), 1u);
  // The centroid of the returns lies ~pi R / 4 = 0.39 m in front of the centre; the
  // corrected feature is within a tenth of the radius (silhouette quantization).
  EXPECT_LT((points[0].position_m - centre).norm(), 0.05);
  EXPECT_NEAR(points[0].radius_m, radius, 0.1);
  LaserFeatureOptions raw;
  raw.circle_correction = false;
  const LaserFeature uncorrected =
      OfKind(ExtractLaserFeatures(scan.ranges, scan.angles, raw), LaserFeatureKind::kPoint)[0];
  EXPECT_GT((uncorrected.position_m - centre).norm(), 0.3);
}

TEST(LaserFeatures, SeparatesBargeBuoysAndPilesByRangeJumps) {
  World world = Barge();
  world.circles.emplace_back(Point2(8.0, -6.0), 0.4);   // buoy
  world.circles.emplace_back(Point2(-4.0, -9.0), 0.3);  // pile, behind-right
  world.circles.emplace_back(Point2(6.0, 2.0), 0.25);   // small buoy in front of the barge
  std::mt19937 rng(3);
  const Scan scan = Simulate(world, 0.02, &rng);
  const LaserFeatureSummary s = ExtractLaserFeatures(scan.ranges, scan.angles);
  const std::vector<LaserFeature> points = OfKind(s, LaserFeatureKind::kPoint);
  ASSERT_EQ(points.size(), 3u);
  // The buoy in front of the barge occludes it: the barge splits in two clusters, and the
  // corner is still found once.
  EXPECT_EQ(OfKind(s, LaserFeatureKind::kCorner).size(), 1u);
  for (const auto& [c, radius] : world.circles) {
    double best = 1e9;
    for (const LaserFeature& f : points) best = std::min(best, (f.position_m - c).norm());
    EXPECT_LT(best, 0.12) << "circle at " << c.transpose();
  }
}

TEST(LaserFeatures, FlatPieceIsNotAPointFeatureButARoundObjectIs) {
  // A 1.2 m piece of wall (as an occluded barge side shows) and a 0.5 m buoy, both small
  // clusters. Without the flatness test the wall piece becomes a point pushed inside the
  // wall by the circle model; with it only the buoy is a point.
  World world;
  world.segments.emplace_back(Point2(10.0, 3.0), Point2(10.4, 4.13));
  world.circles.emplace_back(Point2(12.0, -5.0), 0.5);
  std::mt19937 rng(7);
  const Scan scan = Simulate(world, 0.02, &rng, 270.0, 0.25);
  EXPECT_EQ(OfKind(ExtractLaserFeatures(scan.ranges, scan.angles), LaserFeatureKind::kPoint).size(),
            2u);
  LaserFeatureOptions opts;
  opts.flat_point_tolerance_m = 0.08;
  const LaserFeatureSummary s = ExtractLaserFeatures(scan.ranges, scan.angles, opts);
  const std::vector<LaserFeature> points = OfKind(s, LaserFeatureKind::kPoint);
  ASSERT_EQ(points.size(), 1u);
  EXPECT_LT((points[0].position_m - Point2(12.0, -5.0)).norm(), 0.1);
  EXPECT_EQ(s.num_discarded_clusters, 1);
  LaserFeatureOptions bad;
  bad.flat_point_tolerance_m = -1.0;
  EXPECT_THROW(bad.Validate(), std::invalid_argument);
}

// The covariance the extractor reports must be the spread one sees over noisy scans:
// average NEES of the corner over Monte Carlo runs inside the 99 % chi-square(2) bounds.
TEST(LaserFeatures, CornerCovarianceIsConsistentOverMonteCarlo) {
  const World world = Barge();
  const Point2 truth = World::Corners(Point2(18.0, 6.0), 20.0, 6.0, -0.4)[2];
  std::mt19937 rng(11);
  LaserFeatureOptions options;
  options.range_sigma_m = 0.03;
  options.bearing_sigma_rad = 1e-6;  // the simulation has no bearing noise
  const int runs = 300;
  double nees_sum = 0.0;
  int found = 0;
  for (int k = 0; k < runs; ++k) {
    const Scan scan = Simulate(world, options.range_sigma_m, &rng);
    const std::vector<LaserFeature> corners =
        OfKind(ExtractLaserFeatures(scan.ranges, scan.angles, options), LaserFeatureKind::kCorner);
    if (corners.size() != 1) continue;
    ++found;
    const Point2 e = corners[0].position_m - truth;
    nees_sum += e.dot(corners[0].covariance_xy.inverse() * e);
  }
  EXPECT_GE(found, runs * 98 / 100);
  const double nees = nees_sum / found;
  // Average of `found` chi-square(2) draws: mean 2, standard deviation 2 / sqrt(found).
  EXPECT_GT(nees, 2.0 - 3.0 * 2.0 / std::sqrt(found));
  EXPECT_LT(nees, 2.0 + 3.0 * 2.0 / std::sqrt(found));
}

TEST(LaserFeatures, LineFitCovarianceMatchesMonteCarlo) {
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.05);
  const double alpha = 0.7, d = 10.0;
  const Point2 n(std::cos(alpha), std::sin(alpha)), t(-std::sin(alpha), std::cos(alpha));
  std::vector<Matrix2> covs(40, Matrix2::Identity() * 0.05 * 0.05);
  double sum_alpha = 0.0, sum_d = 0.0;
  Matrix2 reported = Matrix2::Zero();
  Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
  const int runs = 2000;
  for (int k = 0; k < runs; ++k) {
    std::vector<Point2> pts;
    for (int i = 0; i < 40; ++i) {
      pts.push_back(d * n + (i - 10) * 0.25 * t + Point2(noise(rng), noise(rng)));
    }
    const LaserLine line = FitLineTotalLeastSquares(pts, covs);
    const Eigen::Vector2d e(WrapAngle(line.alpha_rad - alpha), line.d_m - d);
    scatter += e * e.transpose();
    sum_alpha += e(0);
    sum_d += e(1);
    reported = line.covariance_alpha_d;
  }
  scatter /= runs;
  EXPECT_NEAR(sum_alpha / runs, 0.0, 3.0 * std::sqrt(reported(0, 0) / runs));
  EXPECT_NEAR(sum_d / runs, 0.0, 3.0 * std::sqrt(reported(1, 1) / runs));
  // Sample variances within 10 % (2000 samples: ~3 % standard error).
  EXPECT_NEAR(scatter(0, 0) / reported(0, 0), 1.0, 0.1);
  EXPECT_NEAR(scatter(1, 1) / reported(1, 1), 1.0, 0.1);
  EXPECT_NEAR(scatter(0, 1) / std::sqrt(reported(0, 0) * reported(1, 1)),
              reported(0, 1) / std::sqrt(reported(0, 0) * reported(1, 1)), 0.1);
}

TEST(LaserFeatures, IntersectionJacobianMatchesFiniteDifferences) {
  LaserLine a, b;
  a.alpha_rad = 0.3;
  a.d_m = 5.0;
  b.alpha_rad = 1.9;
  b.d_m = 7.0;
  // Covariance with one unit entry at a time turns J C J^T into a column outer product.
  Point2 p0;
  ASSERT_TRUE(IntersectLines(a, b, &p0, nullptr));
  const double h = 1e-6;
  for (int k = 0; k < 4; ++k) {
    LaserLine ap = a, bp = b, am = a, bm = b;
    double* plus[] = {&ap.alpha_rad, &ap.d_m, &bp.alpha_rad, &bp.d_m};
    double* minus[] = {&am.alpha_rad, &am.d_m, &bm.alpha_rad, &bm.d_m};
    *plus[k] += h;
    *minus[k] -= h;
    Point2 pp, pm;
    ASSERT_TRUE(IntersectLines(ap, bp, &pp, nullptr));
    ASSERT_TRUE(IntersectLines(am, bm, &pm, nullptr));
    const Point2 column = (pp - pm) / (2 * h);
    LaserLine ua = a, ub = b;
    ua.covariance_alpha_d.setZero();
    ub.covariance_alpha_d.setZero();
    (k < 2 ? ua : ub).covariance_alpha_d(k % 2, k % 2) = 1.0;
    Matrix2 cov;
    ASSERT_TRUE(IntersectLines(ua, ub, nullptr, &cov));
    EXPECT_NEAR((cov - column * column.transpose()).norm(), 0.0, 1e-6) << "parameter " << k;
  }
}

TEST(LaserFeatures, RejectsMisuse) {
  Eigen::VectorXd r(3), a(2);
  r << 1, 2, 3;
  a << 0, 1;
  EXPECT_THROW(ExtractLaserFeatures(r, a), std::invalid_argument);
  Eigen::VectorXd a3(3);
  a3 << 0, 1, 0.5;
  EXPECT_THROW(ExtractLaserFeatures(r, a3), std::invalid_argument);
  LaserFeatureOptions bad;
  bad.max_range_m = 0.05;
  EXPECT_THROW(bad.Validate(), std::invalid_argument);
  EXPECT_THROW(FitLineTotalLeastSquares({Point2(1, 1)}, {Matrix2::Identity()}),
               std::invalid_argument);
}

TEST(LaserFeatures, EmptyAndAllNoEchoScansGiveNothing) {
  Eigen::VectorXd r = Eigen::VectorXd::Constant(100, kNoEcho);
  Eigen::VectorXd a = Eigen::VectorXd::LinSpaced(100, -1.0, 1.0);
  const LaserFeatureSummary s = ExtractLaserFeatures(r, a);
  EXPECT_TRUE(s.features.empty());
  EXPECT_EQ(s.num_valid_returns, 0);
  EXPECT_TRUE(ExtractLaserFeatures(Eigen::VectorXd(), Eigen::VectorXd()).features.empty());
}

TEST(LaserFeatures, DescendingAnglesGiveTheSameCorner) {
  const World world = Barge();
  const Scan scan = Simulate(world, 0.0, nullptr);
  const Eigen::VectorXd r = scan.ranges.reverse();
  const Eigen::VectorXd a = scan.angles.reverse();
  const std::vector<LaserFeature> fwd =
      OfKind(ExtractLaserFeatures(scan.ranges, scan.angles), LaserFeatureKind::kCorner);
  const std::vector<LaserFeature> rev =
      OfKind(ExtractLaserFeatures(r, a), LaserFeatureKind::kCorner);
  ASSERT_EQ(fwd.size(), 1u);
  ASSERT_EQ(rev.size(), 1u);
  EXPECT_NEAR((fwd[0].position_m - rev[0].position_m).norm(), 0.0, 1e-9);
}

}  // namespace
}  // namespace cslam

namespace cslam {
namespace {

TEST(LaserFeatures, RangeBearingFromTheBodyOriginWithItsCovariance) {
  // A feature 3 m ahead and 4 m to the left of a scanner mounted 1 m forward of the body
  // origin and turned 90 deg to port: in the body frame it is at (1 - 4, 3) = (-3, 3).
  LaserFeature f;
  f.position_m = Point2(3.0, 4.0);
  f.covariance_xy << 0.04, 0.01, 0.01, 0.09;
  const Pose2 mount(1.0, 0.0, kPi / 2);
  const RangeBearingObservations obs = FeaturesAsRangeBearing({f, f}, mount);
  ASSERT_EQ(obs.z.rows(), 2);
  EXPECT_EQ(obs.feature_index, (std::vector<int>{0, 1}));
  EXPECT_NEAR(obs.z(0, 0), std::sqrt(18.0), 1e-12);
  EXPECT_NEAR(obs.z(0, 1), 3 * kPi / 4, 1e-12);
  // The covariance is J C J^T with J the Jacobian of sensor xy -> body (range, bearing),
  // checked against central differences.
  const auto polar = [&](const Eigen::VectorXd& p_s) {
    const Point2 p = mount.head<2>() + Rotation(mount.z()) * p_s;
    Eigen::VectorXd out(2);
    out << p.norm(), std::atan2(p.y(), p.x());
    return out;
  };
  const Eigen::MatrixXd J = testing::NumericJacobian(polar, f.position_m, {1});
  const Matrix2 expected = J * f.covariance_xy * J.transpose();
  EXPECT_LT((obs.covariance[0] - expected).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_EQ(obs.covariance[0], obs.covariance[0].transpose());
  EXPECT_EQ(obs.covariance[1], obs.covariance[0]);
  // A feature on the body origin has no bearing: left out, the others keep their index.
  LaserFeature at_origin;
  at_origin.position_m = Point2(-1.0, 0.0);
  at_origin.covariance_xy = Matrix2::Identity();
  const RangeBearingObservations some =
      FeaturesAsRangeBearing({at_origin, f}, Pose2(1.0, 0.0, 0.0));
  ASSERT_EQ(some.z.rows(), 1);
  EXPECT_EQ(some.feature_index, (std::vector<int>{1}));
  EXPECT_NEAR(some.z(0, 0), std::sqrt(32.0), 1e-12);
}

}  // namespace
}  // namespace cslam
