// Statistical properties of the EKF-SLAM filter: Monte Carlo consistency of the pose NEES and
// the range-bearing NIS (Bar-Shalom, Li & Kirubarajan 2001, §5.4: with N runs the run-averaged
// NEES of an n-dimensional state is chi-square(N n) / N, and must lie inside its two-sided
// 95 % interval), with known and unknown association; and a cluttered scene in which nearest
// neighbour makes wrong associations while JCBB makes none.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <vector>

#include "cslam/chi_square.h"
#include "cslam/ekf_slam.h"
#include "testing/ekf_sim.h"

namespace cslam {
namespace {

using testing::Gaussian;

struct McResult {
  std::vector<double> nees_sum;  // per scan, summed over runs
  std::vector<double> nis_sum;   // per scan, summed over runs and observations
  std::vector<int> nis_count;
  int associations = 0;
  int wrong_associations = 0;
  int features_created = 0;
};

// A boat circling at 1 m/s (radius 8 m) for 40 s among 14 landmarks, range-bearing scans at
// 1 Hz within 10 m, inputs at 10 Hz. Truth starts at the origin with the filter (P0 = 0).
McResult RunMonteCarlo(Association association, bool known_ids, int runs) {
  const double dt = 0.1;
  const int steps = 400;
  const int scan_every = 10;
  const double u_true = 1.0;
  const double r_true = 1.0 / 8.0;
  EkfSlamOptions o;
  o.velocity_u_noise_density = 0.05;
  o.velocity_v_noise_density = 0.03;
  o.yaw_rate_noise_density = 0.005;
  o.range_sigma_m = 0.05;
  o.bearing_sigma_rad = 0.01;
  o.association = association;
  o.max_range_m = 10.0;
  o.delete_after_misses = 1000;  // keep everything: consistency, not map management, is tested
  const Matrix2 R =
      Eigen::Vector2d(o.range_sigma_m * o.range_sigma_m, o.bearing_sigma_rad * o.bearing_sigma_rad)
          .asDiagonal();
  std::vector<Point2> landmarks;
  for (const Point2& p : testing::RingLandmarks(8, 12.0, 0.5, 1))
    landmarks.push_back(p + Point2(0, 8));
  for (const Point2& p : testing::RingLandmarks(6, 4.0, 0.3, 2))
    landmarks.push_back(p + Point2(0, 8));

  McResult res;
  const int scans = steps / scan_every;
  res.nees_sum.assign(scans, 0.0);
  res.nis_sum.assign(scans, 0.0);
  res.nis_count.assign(scans, 0);
  for (int run = 0; run < runs; ++run) {
    Gaussian g(1000 + run);
    EkfSlam f(o, Pose2::Zero(), Matrix3::Zero());
    Pose2 truth = Pose2::Zero();
    std::map<int64_t, int> feature_to_landmark;
    for (int k = 1; k <= steps; ++k) {
      const Eigen::Vector2d vel(u_true + o.velocity_u_noise_density / std::sqrt(dt) * g(),
                                o.velocity_v_noise_density / std::sqrt(dt) * g());
      const double r = r_true + o.yaw_rate_noise_density / std::sqrt(dt) * g();
      truth = PredictPose(truth, {u_true, 0.0, r_true, 1.0, 1.0}, dt);
      f.Predict(dt, vel, r);
      if (k % scan_every != 0) continue;
      const int s = k / scan_every - 1;
      EkfSlam::ObservationRows z(0, 2);
      std::vector<int64_t> ids;
      std::vector<int> which;
      for (int l = 0; l < static_cast<int>(landmarks.size()); ++l) {
        const Vector2 zt = RangeBearing(truth, landmarks[l]);
        if (zt(0) > o.max_range_m) continue;
        z.conservativeResize(z.rows() + 1, 2);
        z.row(z.rows() - 1) << zt(0) + o.range_sigma_m * g(),
            WrapAngle(zt(1) + o.bearing_sigma_rad * g());
        ids.push_back(l);
        which.push_back(l);
      }
      const std::vector<UpdateResult> out = f.UpdateRangeBearing(z, known_ids ? &ids : nullptr, R);
      for (size_t q = 0; q < out.size(); ++q) {
        const UpdateResult& u = out[q];
        if (u.reason == UpdateReason::kInitialized) {
          feature_to_landmark[u.feature_id] = which[q];
          ++res.features_created;
        } else if (u.reason == UpdateReason::kAccepted || u.reason == UpdateReason::kGated) {
          res.nis_sum[s] += u.nis;
          ++res.nis_count[s];
          ++res.associations;
          if (feature_to_landmark.at(u.feature_id) != which[q]) ++res.wrong_associations;
        }
      }
      Eigen::Vector3d e = truth - f.pose();
      e(2) = WrapAngle(e(2));
      res.nees_sum[s] += testing::Nees(e, f.pose_covariance());
    }
  }
  return res;
}

struct BoundsSummary {
  double nees_fraction_inside = 0.0;
  double nis_fraction_inside = 0.0;
  double nees_mean = 0.0;
  double nis_mean = 0.0;
};

BoundsSummary Summarize(const McResult& r, int runs, const char* label) {
  BoundsSummary b;
  const double lo = ChiSquareQuantile(0.025, 3 * runs) / runs;
  const double hi = ChiSquareQuantile(0.975, 3 * runs) / runs;
  int inside = 0, nis_inside = 0, nis_steps = 0;
  double nis_total = 0.0;
  int nis_n = 0;
  for (size_t s = 0; s < r.nees_sum.size(); ++s) {
    const double avg = r.nees_sum[s] / runs;
    b.nees_mean += avg / r.nees_sum.size();
    if (avg >= lo && avg <= hi) ++inside;
    if (r.nis_count[s] > 0) {
      const int m = r.nis_count[s];
      const double nis_avg = r.nis_sum[s] / m;
      const double nlo = ChiSquareQuantile(0.025, 2 * m) / m;
      const double nhi = ChiSquareQuantile(0.975, 2 * m) / m;
      if (nis_avg >= nlo && nis_avg <= nhi) ++nis_inside;
      ++nis_steps;
      nis_total += r.nis_sum[s];
      nis_n += m;
    }
  }
  b.nees_fraction_inside = static_cast<double>(inside) / r.nees_sum.size();
  b.nis_fraction_inside = static_cast<double>(nis_inside) / nis_steps;
  b.nis_mean = nis_total / nis_n;
  std::printf(
      "%s: NEES bounds [%.3f, %.3f], mean %.3f, %.0f%% of scans inside; NIS mean %.3f, "
      "%.0f%% of scans inside; %d associations, %d wrong, %d features created\n",
      label, lo, hi, b.nees_mean, 100 * b.nees_fraction_inside, b.nis_mean,
      100 * b.nis_fraction_inside, r.associations, r.wrong_associations, r.features_created);
  return b;
}

constexpr int kRuns = 50;

// 95 % of the scans are expected inside; 85 % leaves room for the sampling spread of 40
// correlated checks while still failing a filter whose NEES is off by a factor of ~1.3.
constexpr double kMinFractionInside = 0.85;

void ExpectConsistent(const BoundsSummary& b, const McResult& r) {
  EXPECT_GE(b.nees_fraction_inside, kMinFractionInside);
  EXPECT_GE(b.nis_fraction_inside, kMinFractionInside);
  // The time-averaged values must also lie inside their own 95 % intervals, taken over all
  // runs and scans as if independent (Bar-Shalom's time-average test); for NIS this is tight.
  const double n_nees = static_cast<double>(kRuns * r.nees_sum.size());
  EXPECT_GE(b.nees_mean, ChiSquareQuantile(0.025, 3 * n_nees) / n_nees * 0.9);
  EXPECT_LE(b.nees_mean, ChiSquareQuantile(0.975, 3 * n_nees) / n_nees * 1.1);
  EXPECT_GT(b.nis_mean, 1.8);
  EXPECT_LT(b.nis_mean, 2.2);
}

// A true pairing falls outside the individual gate with probability 1 - 0.99 and beyond the
// new-feature gate with probability 1e-4, when it becomes a duplicate feature: expect about
// 1e-4 of the associations as duplicates, and fail well above that.
void ExpectFewDuplicates(const McResult& r) {
  EXPECT_GE(r.features_created, 14 * kRuns);
  EXPECT_LE(r.features_created - 14 * kRuns, 1 + 5e-4 * r.associations);
}

TEST(EkfSlamConsistency, MonteCarloKnownAssociation) {
  const McResult r = RunMonteCarlo(Association::kKnown, true, kRuns);
  const BoundsSummary b = Summarize(r, kRuns, "known");
  ExpectConsistent(b, r);
  EXPECT_EQ(r.wrong_associations, 0);
  EXPECT_EQ(r.features_created, 14 * kRuns);
}

TEST(EkfSlamConsistency, MonteCarloUnknownAssociationJcbb) {
  const McResult r = RunMonteCarlo(Association::kJcbb, false, kRuns);
  const BoundsSummary b = Summarize(r, kRuns, "jcbb");
  ExpectConsistent(b, r);
  EXPECT_EQ(r.wrong_associations, 0);
  ExpectFewDuplicates(r);
}

TEST(EkfSlamConsistency, MonteCarloUnknownAssociationNearestNeighbour) {
  const McResult r = RunMonteCarlo(Association::kNearestNeighbour, false, kRuns);
  const BoundsSummary b = Summarize(r, kRuns, "nearest");
  ExpectConsistent(b, r);
  EXPECT_EQ(r.wrong_associations, 0);
  ExpectFewDuplicates(r);
}

// --- clutter ---------------------------------------------------------------------------------

struct ClutterOutcome {
  int nn_wrong = 0;
  int jcbb_wrong = 0;
  int jcbb_paired = 0;
  double error_after_jcbb = 0.0;
  double error_after_nn = 0.0;
  double error_before = 0.0;
};

// The estimated pose is off the true one by an amount its covariance allows. For every real
// feature a clutter feature sits near where the observation of the real one lands when
// back-projected from the estimated pose (displaced by 0.4 m in a different direction each
// time), so each observation is individually closer to clutter, but the clutter pairings do
// not share one pose error and are jointly incompatible.
ClutterOutcome ClutterScene(const Pose2& truth, const Matrix3& pose_cov) {
  EkfSlamOptions o;
  o.range_sigma_m = 0.05;
  o.bearing_sigma_rad = 0.005;
  const Matrix2 R = Eigen::Vector2d(0.05 * 0.05, 0.005 * 0.005).asDiagonal();
  const Pose2 estimate = Pose2::Zero();
  const std::vector<Point2> real = {{6, -3}, {7, 0}, {5, 3}, {8, 4}, {9, -2}, {6.5, 6}};
  std::vector<Point2> all = real;
  Gaussian g(77);
  EkfSlam::ObservationRows z(real.size(), 2);
  for (size_t j = 0; j < real.size(); ++j) {
    const Vector2 zt = RangeBearing(truth, real[j]);
    const Point2 back = InverseRangeBearing(estimate, zt);
    const double a = 2.0 * M_PI * j / real.size() + 0.3;
    all.push_back(back + 0.4 * Point2(std::cos(a), std::sin(a)));
    z.row(j) << zt(0) + 0.05 * g(), zt(1) + 0.005 * g();
  }
  const int m = static_cast<int>(all.size());
  Eigen::VectorXd x(3 + 2 * m);
  x.head<3>() = estimate;
  Eigen::MatrixXd P = Eigen::MatrixXd::Identity(3 + 2 * m, 3 + 2 * m) * 1e-4;
  P.topLeftCorner<3, 3>() = pose_cov;
  std::vector<int64_t> ids;
  for (int k = 0; k < m; ++k) {
    x.segment<2>(3 + 2 * k) = all[k];
    ids.push_back(k);  // 0..5 real, 6..11 clutter
  }
  ClutterOutcome out;
  for (Association mode : {Association::kNearestNeighbour, Association::kJcbb}) {
    o.association = mode;
    EkfSlam f(o, estimate, pose_cov);
    f.SetState(x, P, ids, std::vector<bool>(m, true));
    const std::vector<int> a = f.Associate(z, R, mode);
    int wrong = 0, paired = 0;
    for (size_t j = 0; j < real.size(); ++j) {
      if (a[j] >= 0) ++paired;
      if (a[j] != static_cast<int>(j)) ++wrong;
    }
    f.UpdateRangeBearing(z, nullptr, R);
    const double err = (f.pose().head<2>() - truth.head<2>()).norm();
    out.error_before = (estimate.head<2>() - truth.head<2>()).norm();
    if (mode == Association::kNearestNeighbour) {
      out.nn_wrong = wrong;
      out.error_after_nn = err;
    } else {
      out.jcbb_wrong = wrong;
      out.jcbb_paired = paired;
      out.error_after_jcbb = err;
    }
  }
  std::printf(
      "clutter: NN wrong %d, JCBB wrong %d (paired %d); position error %.3f -> NN %.3f, JCBB %.3f "
      "m\n",
      out.nn_wrong, out.jcbb_wrong, out.jcbb_paired, out.error_before, out.error_after_nn,
      out.error_after_jcbb);
  return out;
}

TEST(EkfSlamAssociation, ClutterTranslationErrorNearestNeighbourFailsJcbbDoesNot) {
  const ClutterOutcome c =
      ClutterScene(Pose2(0.6, 0.0, 0.0), Eigen::Vector3d(0.25, 0.25, 1e-4).asDiagonal());
  EXPECT_GE(c.nn_wrong, 3);
  EXPECT_EQ(c.jcbb_wrong, 0);
  EXPECT_EQ(c.jcbb_paired, 6);
  EXPECT_LT(c.error_after_jcbb, 0.1);
  EXPECT_GT(c.error_after_nn, 5.0 * c.error_after_jcbb);
}

TEST(EkfSlamAssociation, ClutterHeadingErrorNearestNeighbourFailsJcbbDoesNot) {
  const ClutterOutcome c =
      ClutterScene(Pose2(0.1, -0.1, 0.09), Eigen::Vector3d(0.04, 0.04, 0.004).asDiagonal());
  EXPECT_GE(c.nn_wrong, 3);
  EXPECT_EQ(c.jcbb_wrong, 0);
  EXPECT_EQ(c.jcbb_paired, 6);
}

}  // namespace
}  // namespace cslam
