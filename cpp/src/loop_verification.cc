#include "cslam/loop_verification.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>

#include "cslam/feature_alignment.h"
#include "cslam/se2.h"
#include "validation.h"

namespace cslam {
namespace {

struct Consensus {
  int count = 0;
  double residual_sum = 0.0;
  std::vector<Correspondence> inliers;

  // More inliers win; on a tie the tighter fit.
  bool BetterThan(const Consensus& other) const {
    return count > other.count || (count == other.count && residual_sum < other.residual_sum);
  }
};

// One-to-one inliers of T_a_b: correspondences within the threshold, the tightest first, each
// keypoint of a and of b used once (a keypoint matched twice is one piece of evidence).
Consensus CountInliers(const Pose2& T_a_b, const Eigen::Ref<const Eigen::Matrix2Xd>& points_a,
                       const Eigen::Ref<const Eigen::Matrix2Xd>& points_b,
                       const std::vector<Correspondence>& correspondences, double threshold_m) {
  const Matrix2 R = Rotation(T_a_b(2));
  std::vector<std::pair<double, size_t>> close;
  for (size_t c = 0; c < correspondences.size(); ++c) {
    const Correspondence& k = correspondences[c];
    const double r = (points_a.col(k.a) - (R * points_b.col(k.b) + T_a_b.head<2>())).norm();
    if (r <= threshold_m) close.emplace_back(r, c);
  }
  std::sort(close.begin(), close.end());
  std::vector<bool> used_a(static_cast<size_t>(points_a.cols()), false);
  std::vector<bool> used_b(static_cast<size_t>(points_b.cols()), false);
  Consensus out;
  for (const auto& [r, c] : close) {
    const Correspondence& k = correspondences[c];
    if (used_a[static_cast<size_t>(k.a)] || used_b[static_cast<size_t>(k.b)]) continue;
    used_a[static_cast<size_t>(k.a)] = used_b[static_cast<size_t>(k.b)] = true;
    out.inliers.push_back(k);
    out.residual_sum += r;
  }
  out.count = static_cast<int>(out.inliers.size());
  return out;
}

Pose2 FitOnInliers(const Eigen::Ref<const Eigen::Matrix2Xd>& points_a,
                   const Eigen::Ref<const Eigen::Matrix2Xd>& points_b,
                   const std::vector<Correspondence>& inliers) {
  Eigen::Matrix2Xd from(2, inliers.size()), to(2, inliers.size());
  for (size_t k = 0; k < inliers.size(); ++k) {
    from.col(static_cast<Eigen::Index>(k)) = points_b.col(inliers[k].b);
    to.col(static_cast<Eigen::Index>(k)) = points_a.col(inliers[k].a);
  }
  return FitRigidTransform(from, to);
}

// Least squares on the inliers, recounting after each fit while the consensus improves.
void Refine(const Eigen::Ref<const Eigen::Matrix2Xd>& points_a,
            const Eigen::Ref<const Eigen::Matrix2Xd>& points_b,
            const std::vector<Correspondence>& correspondences, double threshold_m, Pose2* T,
            Consensus* consensus) {
  for (int iteration = 0; iteration < 3 && consensus->count >= 2; ++iteration) {
    const Pose2 fitted = FitOnInliers(points_a, points_b, consensus->inliers);
    Consensus next = CountInliers(fitted, points_a, points_b, correspondences, threshold_m);
    if (next.count < consensus->count) break;
    *T = fitted;
    *consensus = std::move(next);
  }
}

// Largest distance between where T1 and T2 put the b side of the given correspondences.
double MaxDisplacement(const Pose2& T1, const Pose2& T2,
                       const Eigen::Ref<const Eigen::Matrix2Xd>& points_b,
                       const std::vector<Correspondence>& on) {
  const Matrix2 R1 = Rotation(T1(2));
  const Matrix2 R2 = Rotation(T2(2));
  double worst = 0.0;
  for (const Correspondence& k : on) {
    const Point2 p = points_b.col(k.b);
    worst = std::max(worst, ((R1 * p + T1.head<2>()) - (R2 * p + T2.head<2>())).norm());
  }
  return worst;
}

}  // namespace

void LoopVerificationOptions::Validate() const {
  Require(max_descriptor_distance > 0.0,
          "LoopVerificationOptions.max_descriptor_distance must be > 0");
  Require(matches_per_keypoint >= 1, "LoopVerificationOptions.matches_per_keypoint must be >= 1");
  Require(inlier_threshold_m > 0.0, "LoopVerificationOptions.inlier_threshold_m must be > 0");
  Require(min_sample_separation_m >= 0.0,
          "LoopVerificationOptions.min_sample_separation_m must be >= 0");
  Require(max_iterations >= 1, "LoopVerificationOptions.max_iterations must be >= 1");
  Require(min_inliers >= 3,
          "LoopVerificationOptions.min_inliers must be >= 3 (any two correspondences fit)");
  Require(second_hypothesis_ratio > 0.0,
          "LoopVerificationOptions.second_hypothesis_ratio must be > 0");
  Require(distinct_displacement_m > 0.0,
          "LoopVerificationOptions.distinct_displacement_m must be > 0");
  Require(keypoint_sigma_m > 0.0, "LoopVerificationOptions.keypoint_sigma_m must be > 0");
}

const char* ToString(LoopVerificationReason reason) {
  switch (reason) {
    case LoopVerificationReason::kAccepted:
      return "accepted";
    case LoopVerificationReason::kTooFewCorrespondences:
      return "too_few_correspondences";
    case LoopVerificationReason::kTooFewInliers:
      return "too_few_inliers";
    case LoopVerificationReason::kAmbiguous:
      return "ambiguous";
  }
  return "unknown";
}

std::vector<Correspondence> MatchDescriptors(const Eigen::Ref<const DescriptorMatrix>& a,
                                             const Eigen::Ref<const DescriptorMatrix>& b,
                                             const LoopVerificationOptions& options) {
  options.Validate();
  Require(a.cols() == b.cols(), "MatchDescriptors: descriptors of different widths (" +
                                    std::to_string(a.cols()) + " and " + std::to_string(b.cols()) +
                                    ")");
  std::vector<Correspondence> out;
  if (a.rows() == 0 || b.rows() == 0) return out;
  // |x - y|^2 = |x|^2 + |y|^2 - 2 x.y for all pairs in one product.
  const Eigen::VectorXd na = a.rowwise().squaredNorm();
  const Eigen::VectorXd nb = b.rowwise().squaredNorm();
  Eigen::MatrixXd d2 = -2.0 * (a * b.transpose());
  d2.colwise() += na;
  d2.rowwise() += nb.transpose();
  const Eigen::Index keep = std::min<Eigen::Index>(options.matches_per_keypoint, b.rows());
  std::vector<std::pair<double, int>> row(static_cast<size_t>(b.rows()));
  for (Eigen::Index i = 0; i < a.rows(); ++i) {
    for (Eigen::Index j = 0; j < b.rows(); ++j) {
      row[static_cast<size_t>(j)] = {std::sqrt(std::max(0.0, d2(i, j))), static_cast<int>(j)};
    }
    std::partial_sort(row.begin(), row.begin() + keep, row.end());
    for (Eigen::Index m = 0; m < keep; ++m) {
      const auto& [distance, j] = row[static_cast<size_t>(m)];
      if (distance > options.max_descriptor_distance) break;
      out.push_back({static_cast<int>(i), j, distance});
    }
  }
  return out;
}

LoopVerificationResult RansacSe2(const Eigen::Ref<const Eigen::Matrix2Xd>& points_a,
                                 const Eigen::Ref<const Eigen::Matrix2Xd>& points_b,
                                 const std::vector<Correspondence>& correspondences,
                                 const LoopVerificationOptions& options) {
  options.Validate();
  Require(points_a.allFinite() && points_b.allFinite(), "RansacSe2: points must be finite");
  for (const Correspondence& k : correspondences) {
    Require(k.a >= 0 && k.a < points_a.cols() && k.b >= 0 && k.b < points_b.cols(),
            "RansacSe2: correspondence index out of range");
  }
  LoopVerificationResult result;
  const int n = static_cast<int>(correspondences.size());
  result.correspondences = n;
  if (n < options.min_inliers) {
    result.reason = LoopVerificationReason::kTooFewCorrespondences;
    return result;
  }
  const double thr = options.inlier_threshold_m;
  struct Hypothesis {
    Pose2 T;
    int count;
  };
  std::vector<Hypothesis> hypotheses;
  Consensus best;
  Pose2 best_T = Pose2::Zero();
  const auto try_pair = [&](int i, int j) {
    const Correspondence& ki = correspondences[static_cast<size_t>(i)];
    const Correspondence& kj = correspondences[static_cast<size_t>(j)];
    if (ki.a == kj.a || ki.b == kj.b) return;
    const double length_a = (points_a.col(kj.a) - points_a.col(ki.a)).norm();
    const double length_b = (points_b.col(kj.b) - points_b.col(ki.b)).norm();
    if (length_a < options.min_sample_separation_m) return;
    // A rigid motion keeps the distance: a pair that does not cannot hold two inliers.
    if (std::abs(length_a - length_b) > 2.0 * thr) return;
    const Pose2 T = FitOnInliers(points_a, points_b, {ki, kj});
    Consensus c = CountInliers(T, points_a, points_b, correspondences, thr);
    hypotheses.push_back({T, c.count});
    if (c.BetterThan(best)) {
      best = std::move(c);
      best_T = T;
    }
  };
  const long long num_pairs = static_cast<long long>(n) * (n - 1) / 2;
  if (num_pairs <= options.max_iterations) {
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < n; ++j) try_pair(i, j);
    }
  } else {
    // mt19937_64's sequence is fixed by the standard; the modulo reduction is ours, so the
    // draws are the same on every platform.
    std::mt19937_64 engine(options.seed);
    const auto un = static_cast<std::uint64_t>(n);
    for (int it = 0; it < options.max_iterations; ++it) {
      const int i = static_cast<int>(engine() % un);
      int j = static_cast<int>(engine() % (un - 1));
      if (j >= i) ++j;
      try_pair(i, j);
    }
  }
  Refine(points_a, points_b, correspondences, thr, &best_T, &best);
  result.transform = best_T;
  result.inliers = best.count;
  result.inlier_correspondences = best.inliers;

  // The strongest rival: the hypothesis with most inliers among those that move the best's
  // inliers elsewhere, refined the same way (so it is judged as fairly as the best).
  const Hypothesis* rival = nullptr;
  for (const Hypothesis& h : hypotheses) {
    if (MaxDisplacement(h.T, best_T, points_b, best.inliers) <= options.distinct_displacement_m) {
      continue;
    }
    if (rival == nullptr || h.count > rival->count) rival = &h;
  }
  if (rival != nullptr) {
    Pose2 rival_T = rival->T;
    Consensus rival_c = CountInliers(rival_T, points_a, points_b, correspondences, thr);
    Pose2 refined_T = rival_T;
    Consensus refined_c = rival_c;
    Refine(points_a, points_b, correspondences, thr, &refined_T, &refined_c);
    if (MaxDisplacement(refined_T, best_T, points_b, best.inliers) >
        options.distinct_displacement_m) {
      rival_T = refined_T;
      rival_c = std::move(refined_c);
    }
    result.second_inliers = rival_c.count;
    result.second_transform = rival_T;
  }

  // Covariance of the least-squares fit: residual a - T (+) b, Jacobian J_T of T (+) b.
  double squared_sum = 0.0;
  Matrix3 information = Matrix3::Zero();
  for (const Correspondence& k : best.inliers) {
    Matrix23 J_T;
    const Point2 mapped = TransformPoint(best_T, points_b.col(k.b), &J_T);
    squared_sum += (points_a.col(k.a) - mapped).squaredNorm();
    information += J_T.transpose() * J_T;
  }
  const int m = best.count;
  result.rms_residual_m = m > 0 ? std::sqrt(squared_sum / m) : 0.0;
  // Each residual carries two keypoints' noise, hence the floor 2 sigma^2.
  const double floor_variance = 2.0 * options.keypoint_sigma_m * options.keypoint_sigma_m;
  const double variance =
      m > 3 ? std::max(floor_variance, squared_sum / (2 * m - 3)) : floor_variance;
  if (m >= 2 && std::abs(information.determinant()) > 1e-12) {
    result.covariance = variance * information.inverse();
    result.covariance = 0.5 * (result.covariance + result.covariance.transpose()).eval();
  }

  if (m < options.min_inliers) {
    result.reason = LoopVerificationReason::kTooFewInliers;
    return result;
  }
  if (result.second_inliers >= options.second_hypothesis_ratio * m) {
    result.reason = LoopVerificationReason::kAmbiguous;
    return result;
  }
  result.accepted = true;
  result.reason = LoopVerificationReason::kAccepted;
  return result;
}

LoopVerificationResult VerifyLoop(const ScanKeypoints& a, const ScanKeypoints& b,
                                  const LoopVerificationOptions& options) {
  const std::vector<Correspondence> correspondences =
      MatchDescriptors(a.descriptors, b.descriptors, options);
  return RansacSe2(a.positions_m, b.positions_m, correspondences, options);
}

}  // namespace cslam
