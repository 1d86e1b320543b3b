#include "cslam/place_recognition.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>

#include "testing/scan_sim.h"

namespace cslam {
namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Matrix2Xd Rotated(const Eigen::Matrix2Xd& points, double angle_rad) {
  return Rotation(angle_rad) * points;
}

TEST(ScanKeypoints, FindTheCornersOfARoomAndNotItsWalls) {
  const testing::World world = testing::OfficeRoom();
  const Pose2 pose(7.0, 2.0, 0.3);
  const Eigen::Matrix2Xd scan = testing::CastScan(world, pose, testing::FullTurnScanner());
  const ScanKeypoints kp = ExtractScanKeypoints(scan);
  ASSERT_GE(kp.positions_m.cols(), 5);
  // Every keypoint lies near a corner of the world (a segment end), not on a wall's middle.
  for (Eigen::Index k = 0; k < kp.positions_m.cols(); ++k) {
    const Point2 p_world = TransformPoint(pose, kp.positions_m.col(k));
    double nearest = 1e9;
    for (const testing::Segment& s : world) nearest = std::min(nearest, (s.from - p_world).norm());
    EXPECT_LT(nearest, 0.2) << "keypoint " << k << " at " << p_world.transpose();
  }
  EXPECT_EQ(kp.descriptors.rows(), kp.positions_m.cols());
  EXPECT_EQ(kp.descriptors.cols(), ScanKeypointOptions().DescriptorSize());
  for (Eigen::Index k = 0; k < kp.descriptors.rows(); ++k) {
    EXPECT_NEAR(kp.descriptors.row(k).norm(), 1.0, 1e-12);
  }
  // Ordered by decreasing curvature.
  for (Eigen::Index k = 1; k < kp.curvature.size(); ++k) {
    EXPECT_LE(kp.curvature(k), kp.curvature(k - 1));
  }
}

TEST(ScanKeypoints, AStraightWallHasNone) {
  testing::World world;
  world.push_back({{-30, 2}, {30, 2}});
  const Eigen::Matrix2Xd scan =
      testing::CastScan(world, Pose2(0, 0, 0), testing::FullTurnScanner());
  ASSERT_GT(scan.cols(), 100);
  EXPECT_EQ(ExtractScanKeypoints(scan).positions_m.cols(), 0);
}

TEST(ScanKeypoints, RotatingTheScanRotatesKeypointsAndKeepsDescriptors) {
  const Eigen::Matrix2Xd scan =
      testing::CastScan(testing::OfficeRoom(), Pose2(3.0, 2.0, 0.0), testing::FullTurnScanner());
  const ScanKeypoints a = ExtractScanKeypoints(scan);
  const double angle = 1.1;
  const ScanKeypoints b = ExtractScanKeypoints(Rotated(scan, angle));
  ASSERT_EQ(a.positions_m.cols(), b.positions_m.cols());
  ASSERT_GE(a.positions_m.cols(), 5);
  for (Eigen::Index k = 0; k < a.positions_m.cols(); ++k) {
    EXPECT_LT((Rotation(angle) * a.positions_m.col(k) - b.positions_m.col(k)).norm(), 1e-9);
    EXPECT_NEAR(WrapAngle(b.orientation_rad(k) - a.orientation_rad(k) - angle), 0.0, 1e-9);
    EXPECT_LT((a.descriptors.row(k) - b.descriptors.row(k)).norm(), 1e-9);
  }
}

TEST(ScanKeypoints, ASensorTurnedInPlaceSeesTheSameDescriptors) {
  // Not the same points turned: the beams hit the walls elsewhere. Each corner must still be
  // found and described alike (the descriptor's nearest neighbour is the same corner).
  const testing::World world = testing::OfficeRoom();
  const Pose2 pose_a(3.0, 2.0, 0.0);
  const Pose2 pose_b(3.0, 2.0, 0.77);
  const ScanKeypoints a =
      ExtractScanKeypoints(testing::CastScan(world, pose_a, testing::FullTurnScanner()));
  const ScanKeypoints b =
      ExtractScanKeypoints(testing::CastScan(world, pose_b, testing::FullTurnScanner()));
  int same_corner = 0;
  int compared = 0;
  for (Eigen::Index i = 0; i < a.positions_m.cols(); ++i) {
    const Point2 pa = TransformPoint(pose_a, a.positions_m.col(i));
    Eigen::Index nearest_j = -1;
    double nearest_d = 1e9;
    for (Eigen::Index j = 0; j < b.descriptors.rows(); ++j) {
      const double d = (a.descriptors.row(i) - b.descriptors.row(j)).norm();
      if (d < nearest_d) {
        nearest_d = d;
        nearest_j = j;
      }
    }
    ASSERT_GE(nearest_j, 0);
    ++compared;
    if ((TransformPoint(pose_b, b.positions_m.col(nearest_j)) - pa).norm() < 0.15) ++same_corner;
  }
  ASSERT_GE(compared, 5);
  EXPECT_GE(same_corner, compared - 1);
}

TEST(ScanKeypoints, BadInputThrows) {
  ScanKeypointOptions bad;
  bad.support_radius_m = 0.1;
  EXPECT_THROW(bad.Validate(), std::invalid_argument);
  Eigen::Matrix2Xd scan = Eigen::Matrix2Xd::Zero(2, 3);
  scan(0, 1) = std::nan("");
  EXPECT_THROW(ExtractScanKeypoints(scan), std::invalid_argument);
}

TEST(Haloc, ProjectionsAreOrthonormalAndTheSameForTheSameSeed) {
  const HalocHasher a(60), b(60);
  const Eigen::MatrixXd& V = a.projections();
  ASSERT_EQ(V.rows(), 60);
  ASSERT_EQ(V.cols(), 16);
  EXPECT_LT((V.transpose() * V - Eigen::MatrixXd::Identity(16, 16)).norm(), 1e-12);
  EXPECT_EQ(V, b.projections());
  HalocOptions other;
  other.seed = 7;
  EXPECT_GT((HalocHasher(60, other).projections() - V).norm(), 1.0);
  HalocOptions too_many;
  too_many.num_projections = 61;
  EXPECT_THROW(HalocHasher(60, too_many), std::invalid_argument);
}

TEST(Haloc, HashIsRotationInvariant) {
  const testing::World room = testing::OfficeRoom();
  const HalocHasher hasher(ScanKeypointOptions().DescriptorSize());
  const Eigen::Matrix2Xd here =
      testing::CastScan(room, Pose2(3.0, 2.0, 0.0), testing::FullTurnScanner());
  const Eigen::VectorXf h = hasher.Hash(ExtractScanKeypoints(here));
  ASSERT_EQ(h.size(), HalocOptions().HashSize());
  EXPECT_GT(h.cwiseAbs().sum(), 0.0f);
  // 1.1 rad as in the keypoint test: a corner that falls exactly between two beams has two
  // returns of equal curvature, and other angles can let rounding pick the other one.
  const Eigen::VectorXf turned = hasher.Hash(ExtractScanKeypoints(Rotated(here, 1.1)));
  EXPECT_LT(HalocDistance(h, turned), 1e-5);
  // How well it ranks places is measured on real logs (bench/bench_place_recognition.py): a
  // synthetic room with a handful of corners says little about that.
  EXPECT_THROW(HalocDistance(h, Eigen::VectorXf::Zero(3)), std::invalid_argument);
}

TEST(ScanContext, ColumnShiftRecoversTheYaw) {
  const Eigen::Matrix2Xd scan =
      testing::CastScan(testing::OfficeRoom(), Pose2(7.0, 2.0, 0.0), testing::FullTurnScanner());
  const ScanContextOptions options;
  const ScanContext a = MakeScanContext(scan, options);
  // Turning the sensor by +5 sectors (30 degrees) turns the scene by -30 degrees in it.
  const double sector = 2.0 * kPi / options.num_sectors;
  const ScanContext b = MakeScanContext(Rotated(scan, -5 * sector), options);
  const ScanContextMatch match = ScanContextDistance(a, b);
  EXPECT_EQ(match.shift, 5);
  EXPECT_LT(match.distance, 0.05);
  EXPECT_LT((a.ring_key - b.ring_key).cwiseAbs().maxCoeff(), 0.05f);
  const ScanContext elsewhere = MakeScanContext(
      testing::CastScan(testing::OfficeRoom(), Pose2(12.5, 7.5, 0.0), testing::FullTurnScanner()),
      options);
  EXPECT_GT(ScanContextDistance(a, elsewhere).distance, 3 * match.distance + 0.1);
}

Eigen::VectorXf RandomHash(testing::Gaussian* g, int size) {
  Eigen::VectorXf h(size);
  for (int i = 0; i < size; ++i) h(i) = static_cast<float>((*g)());
  return h;
}

TEST(HalocDatabase, QueryIsTheBruteForceAnswerAndSkipsRecentKeyframes) {
  RetrievalOptions options;
  options.exclude_recent_keyframes = 10;
  HalocDatabase db(32, options);
  testing::Gaussian g(3);
  for (int i = 0; i < 1000; ++i) db.Add(100 + i, i * 1000000000LL, RandomHash(&g, 32));
  for (int q = 0; q < 20; ++q) {
    const Eigen::VectorXf h = RandomHash(&g, 32);
    const auto fast = db.Query(h, 999 * 1000000000LL);
    const auto slow = db.QueryBruteForce(h, 999 * 1000000000LL);
    ASSERT_EQ(fast.size(), 5u);
    ASSERT_EQ(slow.size(), 5u);
    for (size_t k = 0; k < fast.size(); ++k) {
      EXPECT_EQ(fast[k].keyframe_id, slow[k].keyframe_id);
      EXPECT_NEAR(fast[k].distance, slow[k].distance, 1e-4);
      EXPECT_LT(fast[k].index, 990);
      if (k > 0) {
        EXPECT_GE(fast[k].distance, fast[k - 1].distance);
      }
    }
  }
  // A stored hash is found first, unless it is among the most recent.
  Eigen::VectorXf stored = RandomHash(&g, 32);
  HalocDatabase small(32, options);
  for (int i = 0; i < 30; ++i) small.Add(i, 0, i == 5 ? stored : RandomHash(&g, 32));
  EXPECT_EQ(small.Query(stored, 0).front().keyframe_id, 5);
  EXPECT_EQ(small.Query(stored, 0).front().distance, 0.0);
  small.Add(30, 0, stored);
  EXPECT_EQ(small.Query(stored, 0, 1).front().keyframe_id, 5);
}

TEST(HalocDatabase, TimeWindowExcludesNeighboursInTime) {
  RetrievalOptions options;
  options.exclude_recent_keyframes = 0;
  options.exclude_window_ns = 5'000'000'000;
  HalocDatabase db(4, options);
  for (int i = 0; i < 20; ++i) {
    db.Add(i, i * 1'000'000'000LL, Eigen::VectorXf::Constant(4, static_cast<float>(i)));
  }
  // Nearest in hash would be 10, 9, 11...; all within 5 s of t = 10 s are skipped.
  const auto got = db.Query(Eigen::VectorXf::Constant(4, 10.0f), 10'000'000'000LL, 2);
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].keyframe_id, 5);
  EXPECT_EQ(got[1].keyframe_id, 15);
  EXPECT_THROW(db.Add(0, 0, Eigen::VectorXf::Zero(3)), std::invalid_argument);
}

TEST(ScanContextDatabase, FindsTheRevisitedPlaceWithItsYaw) {
  const testing::World room = testing::OfficeRoom();
  RetrievalOptions options;
  options.exclude_recent_keyframes = 2;
  ScanContextDatabase db({}, options);
  const std::vector<Pose2> route = {{1.5, 1.5, 0.0},  {3.0, 1.5, 0.0},  {7.0, 1.5, 0.0},
                                    {10.5, 1.5, 1.5}, {12.5, 6.0, 1.5}, {9.0, 8.0, 3.0},
                                    {7.5, 6.0, -1.5}, {5.0, 5.5, 3.0}};
  for (size_t i = 0; i < route.size(); ++i) {
    db.Add(static_cast<int64_t>(i), 0,
           MakeScanContext(testing::CastScan(room, route[i], testing::FullTurnScanner())));
  }
  const ScanContext query =
      MakeScanContext(testing::CastScan(room, Pose2(7.1, 1.6, 0.5), testing::FullTurnScanner()));
  const auto fast = db.Query(query, 0);
  const auto slow = db.QueryBruteForce(query, 0);
  ASSERT_FALSE(fast.empty());
  EXPECT_EQ(fast.front().keyframe_id, 2);
  EXPECT_EQ(slow.front().keyframe_id, 2);
  // The candidate is turned -0.5 rad in the query frame: -0.5 / (2 pi / 60) = 4.8 sectors.
  EXPECT_NEAR(fast.front().shift, -5, 1);
  EXPECT_EQ(fast.size(), 5u);
}

}  // namespace
}  // namespace cslam
