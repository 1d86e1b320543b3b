#include "cslam/loop_verification.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>

#include "testing/scan_sim.h"

namespace cslam {
namespace {

// n points in a 10 m square; b_i = T_a_b^-1 (+) a_i (+ noise), so a_i = T_a_b (+) b_i.
struct PointPairs {
  Eigen::Matrix2Xd a;
  Eigen::Matrix2Xd b;
};

PointPairs MakePairs(const Pose2& T_a_b, int n, double sigma_m, testing::Gaussian* g) {
  PointPairs out{Eigen::Matrix2Xd(2, n), Eigen::Matrix2Xd(2, n)};
  for (int i = 0; i < n; ++i) {
    out.a.col(i) = Point2(10.0 * g->Uniform() - 5.0, 10.0 * g->Uniform() - 5.0);
    out.b.col(i) = InverseTransformPoint(T_a_b, out.a.col(i)) + sigma_m * Point2((*g)(), (*g)());
  }
  return out;
}

TEST(RansacSe2, RecoversAnExactMotionExactly) {
  testing::Gaussian g(11);
  const Pose2 T(1.3, -0.7, 0.9);
  const PointPairs p = MakePairs(T, 12, 0.0, &g);
  std::vector<Correspondence> c;
  for (int i = 0; i < 12; ++i) c.push_back({i, i, 0.0});
  const LoopVerificationResult r = RansacSe2(p.a, p.b, c);
  ASSERT_TRUE(r.accepted) << ToString(r.reason);
  EXPECT_EQ(r.reason, LoopVerificationReason::kAccepted);
  EXPECT_LT((r.transform - T).norm(), 1e-9);
  EXPECT_EQ(r.inliers, 12);
  EXPECT_LT(r.rms_residual_m, 1e-9);
}

TEST(RansacSe2, FindsTheMotionAmongHalfOutliers) {
  testing::Gaussian g(12);
  const Pose2 T(-2.0, 0.5, -2.5);
  const int n = 40;
  const PointPairs p = MakePairs(T, n, 0.02, &g);
  std::vector<Correspondence> c;
  // Half the correspondences are right; the other half pair each point with a random one.
  for (int i = 0; i < n; ++i) {
    const int j = i % 2 == 0 ? i : static_cast<int>(g.Uniform() * n) % n;
    c.push_back({i, j, 0.0});
  }
  LoopVerificationOptions options;
  options.max_iterations = 300;  // 780 pairs: the sampled path, not the exhaustive one
  const LoopVerificationResult r = RansacSe2(p.a, p.b, c, options);
  ASSERT_TRUE(r.accepted) << ToString(r.reason);
  EXPECT_LT((r.transform.head<2>() - T.head<2>()).norm(), 0.03);
  EXPECT_NEAR(WrapAngle(r.transform(2) - T(2)), 0.0, 0.01);
  EXPECT_GE(r.inliers, 20);
  EXPECT_LE(r.inliers, 22);  // a random pairing is rarely within 0.2 m by chance
  EXPECT_LT(r.second_inliers, 5);
  for (const Correspondence& k : r.inlier_correspondences) {
    if (k.a % 2 == 1) {
      EXPECT_LT((p.a.col(k.a) - TransformPoint(T, p.b.col(k.b))).norm(), 0.2);
    }
  }
  // The same seed gives the same answer; the covariance is a covariance.
  const LoopVerificationResult again = RansacSe2(p.a, p.b, c, options);
  EXPECT_EQ(again.transform, r.transform);
  EXPECT_EQ(again.inliers, r.inliers);
  EXPECT_GT(r.covariance.determinant(), 0.0);
  EXPECT_LT((r.covariance - r.covariance.transpose()).norm(), 1e-15);
}

TEST(RansacSe2, CovarianceMatchesTheScatterOfRepeatedFits) {
  // Monte Carlo: refit the same geometry with fresh noise; the spread of the estimates must
  // agree with the reported covariance (within sampling error of 400 runs).
  const Pose2 T(0.5, 0.2, 0.3);
  const double sigma = 0.05;
  testing::Gaussian geometry(5);
  const PointPairs clean = MakePairs(T, 15, 0.0, &geometry);
  testing::Gaussian noise(6);
  std::vector<Correspondence> c;
  for (int i = 0; i < 15; ++i) c.push_back({i, i, 0.0});
  LoopVerificationOptions options;
  options.keypoint_sigma_m = 0.001;  // no floor: the residuals set the variance
  options.inlier_threshold_m = 0.5;
  const int runs = 400;
  Eigen::Matrix<double, 3, Eigen::Dynamic> estimates(3, runs);
  Matrix3 mean_reported = Matrix3::Zero();
  for (int run = 0; run < runs; ++run) {
    Eigen::Matrix2Xd b = clean.b;
    Eigen::Matrix2Xd a = clean.a;
    for (int i = 0; i < 15; ++i) {
      a.col(i) += sigma / std::sqrt(2.0) * Point2(noise(), noise());
      b.col(i) += sigma / std::sqrt(2.0) * Point2(noise(), noise());
    }
    const LoopVerificationResult r = RansacSe2(a, b, c, options);
    ASSERT_EQ(r.inliers, 15);
    estimates.col(run) = r.transform;
    mean_reported += r.covariance / runs;
  }
  const Eigen::Vector3d mean = estimates.rowwise().mean();
  const Eigen::Matrix3Xd centred = estimates.colwise() - mean;
  const Matrix3 empirical = centred * centred.transpose() / (runs - 1);
  for (int d = 0; d < 3; ++d) {
    EXPECT_NEAR(empirical(d, d) / mean_reported(d, d), 1.0, 0.25) << "axis " << d;
  }
}

TEST(VerifyLoop, TwoViewsOfARoomGiveTheirRelativePose) {
  const testing::World room = testing::OfficeRoom();
  const Pose2 pose_a(7.0, 2.0, 0.3);
  const Pose2 pose_b(7.8, 2.6, -0.4);
  testing::Gaussian g(1);
  testing::Scanner scanner = testing::FullTurnScanner();
  scanner.range_sigma_m = 0.01;
  const ScanKeypoints a = ExtractScanKeypoints(testing::CastScan(room, pose_a, scanner, &g));
  const ScanKeypoints b = ExtractScanKeypoints(testing::CastScan(room, pose_b, scanner, &g));
  // The room shows about five corners to both views (the rest are occlusion edges, which
  // are no keypoints): fewer than the default minimum, chosen on real scans.
  LoopVerificationOptions options;
  options.min_inliers = 4;
  const LoopVerificationResult r = VerifyLoop(a, b, options);
  const Pose2 truth = Between(pose_a, pose_b);
  ASSERT_TRUE(r.accepted) << ToString(r.reason) << " inliers " << r.inliers << " second "
                          << r.second_inliers << " of " << r.correspondences;
  // Keypoints sit on beam returns, not on the true corners: a few centimetres.
  EXPECT_LT((r.transform.head<2>() - truth.head<2>()).norm(), 0.06);
  EXPECT_NEAR(WrapAngle(r.transform(2) - truth(2)), 0.0, 0.02);
  EXPECT_GE(r.inliers, options.min_inliers);
  // The reported uncertainty covers the actual error (3 sigma per axis).
  const Eigen::Vector3d error(r.transform(0) - truth(0), r.transform(1) - truth(1),
                              WrapAngle(r.transform(2) - truth(2)));
  for (int d = 0; d < 3; ++d) EXPECT_LT(std::abs(error(d)), 3.0 * std::sqrt(r.covariance(d, d)));
}

TEST(VerifyLoop, DifferentPlacesAreRejected) {
  const testing::World room = testing::OfficeRoom();
  const ScanKeypoints a = ExtractScanKeypoints(
      testing::CastScan(room, Pose2(2.0, 1.5, 0.0), testing::FullTurnScanner()));
  const ScanKeypoints b = ExtractScanKeypoints(
      testing::CastScan(room, Pose2(12.8, 7.8, 2.0), testing::FullTurnScanner()));
  LoopVerificationOptions options;
  options.min_inliers = 4;
  const LoopVerificationResult r = VerifyLoop(a, b, options);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason, LoopVerificationReason::kAccepted);
}

TEST(VerifyLoop, ASymmetricCorridorIsAmbiguous) {
  // Door recesses every 3 m on both walls: seen from the axis, the view shifted by a period
  // or turned by pi fits as well as the truth. Only the second-hypothesis test can tell.
  const testing::World corridor = testing::DoorCorridor();
  testing::Scanner scanner = testing::FullTurnScanner();
  scanner.max_range_m = 10.0;
  const Pose2 pose_a(0.0, 0.0, 0.0);
  const Pose2 pose_b(0.3, 0.05, 0.1);
  const ScanKeypoints a = ExtractScanKeypoints(testing::CastScan(corridor, pose_a, scanner));
  const ScanKeypoints b = ExtractScanKeypoints(testing::CastScan(corridor, pose_b, scanner));
  LoopVerificationOptions options;
  options.min_inliers = 4;
  const LoopVerificationResult r = VerifyLoop(a, b, options);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason, LoopVerificationReason::kAmbiguous)
      << ToString(r.reason) << " inliers " << r.inliers << " second " << r.second_inliers;
  EXPECT_GE(r.inliers, options.min_inliers);
  EXPECT_GE(r.second_inliers, options.second_hypothesis_ratio * r.inliers);
  // With the test off, the same evidence is accepted: the rejection is the ratio's doing.
  options.second_hypothesis_ratio = 1.01;
  EXPECT_TRUE(VerifyLoop(a, b, options).accepted);
}

TEST(VerifyLoop, FewCorrespondencesAndBadInput) {
  const Eigen::Matrix2Xd a = Eigen::Matrix2Xd::Random(2, 3);
  const LoopVerificationResult r = RansacSe2(a, a, {{0, 0, 0.0}, {1, 1, 0.0}});
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason, LoopVerificationReason::kTooFewCorrespondences);
  EXPECT_STREQ(ToString(r.reason), "too_few_correspondences");
  EXPECT_THROW(RansacSe2(a, a, {{0, 5, 0.0}}), std::invalid_argument);
  LoopVerificationOptions bad;
  bad.min_inliers = 2;
  EXPECT_THROW(bad.Validate(), std::invalid_argument);
  EXPECT_THROW(MatchDescriptors(DescriptorMatrix::Zero(2, 4), DescriptorMatrix::Zero(2, 5)),
               std::invalid_argument);
}

}  // namespace
}  // namespace cslam
