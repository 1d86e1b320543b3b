#include "cslam/feature_alignment.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace cslam {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct Scene {
  Eigen::Matrix2Xd local_m;
  Eigen::Matrix2Xd global_m;
  Pose2 T_global_local;
};

// A global map of `n_global` features in a 200 m square; the local sub-map sees `n_common`
// of them (with noise) plus `n_local_only` features the global map does not hold, in a frame
// offset by up to `max_offset_m` and rotated by any yaw.
Scene MakeScene(std::mt19937* rng, int n_global, int n_common, int n_local_only,
                double max_offset_m, double noise_m) {
  std::uniform_real_distribution<double> pos(-100.0, 100.0);
  std::uniform_real_distribution<double> off(-max_offset_m, max_offset_m);
  std::uniform_real_distribution<double> yaw(-kPi, kPi);
  std::normal_distribution<double> g(0.0, noise_m);
  Scene s;
  s.global_m.resize(2, n_global);
  for (int k = 0; k < n_global; ++k) s.global_m.col(k) = Point2(pos(*rng), pos(*rng));
  s.T_global_local = Pose2(off(*rng), off(*rng), yaw(*rng));
  s.local_m.resize(2, n_common + n_local_only);
  for (int k = 0; k < n_common; ++k) {
    s.local_m.col(k) =
        InverseTransformPoint(s.T_global_local, s.global_m.col(k)) + Point2(g(*rng), g(*rng));
  }
  for (int k = 0; k < n_local_only; ++k) {
    // Local-only features lie in the same area but match no global feature.
    Point2 p;
    bool far;
    do {
      p = Point2(pos(*rng), pos(*rng));
      far = true;
      for (int j = 0; j < n_global; ++j) far = far && (s.global_m.col(j) - p).norm() > 5.0;
    } while (!far);
    s.local_m.col(n_common + k) = InverseTransformPoint(s.T_global_local, p);
  }
  return s;
}

bool IsRight(const AlignmentResult& r, const Pose2& truth) {
  return (r.T_global_local.head<2>() - truth.head<2>()).norm() < 1.0 &&
         std::abs(WrapAngle(r.T_global_local(2) - truth(2))) < 0.02;
}

TEST(FitRigidTransform, RecoversExactTransform) {
  const Pose2 T(12.0, -40.0, 2.5);
  Eigen::Matrix2Xd from(2, 5), to(2, 5);
  from << 0, 3, -4, 10, 7, 1, -2, 5, 8, -6;
  for (int k = 0; k < 5; ++k) to.col(k) = TransformPoint(T, from.col(k));
  const Pose2 fit = FitRigidTransform(from, to);
  EXPECT_LT((fit.head<2>() - T.head<2>()).norm(), 1e-9);
  EXPECT_NEAR(WrapAngle(fit(2) - T(2)), 0.0, 1e-12);
}

TEST(AlignConstellations, FourOrMoreCommonFeaturesAlignRightInAtLeast95Percent) {
  std::mt19937 rng(101);
  int right = 0, wrong = 0;
  const int trials = 300;
  for (int t = 0; t < trials; ++t) {
    const int n_common = 4 + t % 5;
    const Scene s = MakeScene(&rng, 20, n_common, 6, 100.0, 0.2);
    const AlignmentResult r = AlignConstellations(s.local_m, s.global_m);
    if (r.aligned && IsRight(r, s.T_global_local)) ++right;
    if (r.aligned && !IsRight(r, s.T_global_local)) ++wrong;
  }
  EXPECT_GE(right, 0.95 * trials) << right << " of " << trials;
  RecordProperty("right", right);
  EXPECT_EQ(wrong, 0);
}

TEST(AlignConstellations, FewerThanThreeCommonFeaturesNeverAlign) {
  std::mt19937 rng(202);
  for (int t = 0; t < 300; ++t) {
    const int n_common = t % 3;  // 0, 1 or 2
    const Scene s = MakeScene(&rng, 20, n_common, 8, 100.0, 0.2);
    const AlignmentResult r = AlignConstellations(s.local_m, s.global_m);
    EXPECT_FALSE(r.aligned) << "trial " << t << " with " << n_common << " common features";
    EXPECT_FALSE(r.reason.empty());
  }
}

TEST(AlignConstellations, SymmetricConstellationIsAmbiguous) {
  // A square seen from inside: four rotations fit equally well.
  Eigen::Matrix2Xd square(2, 4);
  square << 0, 10, 10, 0, 0, 0, 10, 10;
  const AlignmentResult r = AlignConstellations(square, square);
  EXPECT_FALSE(r.aligned);
  EXPECT_EQ(r.inliers, r.runner_up_inliers);
}

TEST(AlignConstellations, CovarianceShrinksWithMoreInliers) {
  std::mt19937 rng(303);
  const Scene few = MakeScene(&rng, 20, 5, 0, 50.0, 0.0);
  const Scene many = MakeScene(&rng, 20, 15, 0, 50.0, 0.0);
  const AlignmentResult a = AlignConstellations(few.local_m, few.global_m);
  const AlignmentResult b = AlignConstellations(many.local_m, many.global_m);
  ASSERT_TRUE(a.aligned);
  ASSERT_TRUE(b.aligned);
  EXPECT_LT(b.covariance.trace(), a.covariance.trace());
  EXPECT_LT(a.rms_residual_m, 1e-9);
}

TEST(AlignConstellations, InvalidOptionsThrow) {
  AlignmentOptions o;
  o.min_inliers = 2;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  o = AlignmentOptions();
  o.inlier_distance_m = 0.0;
  EXPECT_THROW(AlignConstellations(Eigen::Matrix2Xd(2, 5), Eigen::Matrix2Xd(2, 5), o),
               std::invalid_argument);
}

}  // namespace
}  // namespace cslam
