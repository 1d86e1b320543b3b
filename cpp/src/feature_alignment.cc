#include "cslam/feature_alignment.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include "validation.h"

namespace cslam {
namespace {

struct Hypothesis {
  Pose2 T;
  int score;
};

// One-to-one inliers of T: each local feature takes its nearest free global feature within
// the gate, nearest pairs first so a close match is never displaced by a looser one.
std::vector<std::pair<int, int>> Inliers(const Pose2& T, const Eigen::Matrix2Xd& local_m,
                                         const Eigen::Matrix2Xd& global_m, double gate_m) {
  struct Cand {
    double d2;
    int i, j;
  };
  std::vector<Cand> cands;
  const double gate2 = gate_m * gate_m;
  const Matrix2 R = Rotation(T(2));
  for (Eigen::Index i = 0; i < local_m.cols(); ++i) {
    const Point2 q = T.head<2>() + R * local_m.col(i);
    for (Eigen::Index j = 0; j < global_m.cols(); ++j) {
      const double d2 = (global_m.col(j) - q).squaredNorm();
      if (d2 < gate2) cands.push_back({d2, static_cast<int>(i), static_cast<int>(j)});
    }
  }
  std::sort(cands.begin(), cands.end(), [](const Cand& a, const Cand& b) { return a.d2 < b.d2; });
  std::vector<bool> used_i(local_m.cols(), false), used_j(global_m.cols(), false);
  std::vector<std::pair<int, int>> out;
  for (const Cand& c : cands) {
    if (used_i[c.i] || used_j[c.j]) continue;
    used_i[c.i] = used_j[c.j] = true;
    out.emplace_back(c.i, c.j);
  }
  return out;
}

// Largest displacement between where T1 and T2 put any local feature.
double MaxDisplacement(const Pose2& T1, const Pose2& T2, const Eigen::Matrix2Xd& local_m) {
  const Matrix2 R1 = Rotation(T1(2)), R2 = Rotation(T2(2));
  double worst = 0.0;
  for (Eigen::Index i = 0; i < local_m.cols(); ++i) {
    const Point2 a = T1.head<2>() + R1 * local_m.col(i);
    const Point2 b = T2.head<2>() + R2 * local_m.col(i);
    worst = std::max(worst, (a - b).norm());
  }
  return worst;
}

}  // namespace

void AlignmentOptions::validate() const {
  Require(inlier_distance_m > 0.0, "AlignmentOptions: inlier_distance_m must be > 0");
  Require(pair_distance_tolerance_m > 0.0,
          "AlignmentOptions: pair_distance_tolerance_m must be > 0");
  Require(min_pair_length_m >= 0.0, "AlignmentOptions: min_pair_length_m must be >= 0");
  Require(min_inliers >= 3, "AlignmentOptions: min_inliers must be >= 3 (2 points always fit)");
  Require(ambiguity_margin >= 0, "AlignmentOptions: ambiguity_margin must be >= 0");
  Require(max_hypotheses >= 1, "AlignmentOptions: max_hypotheses must be >= 1");
  Require(point_sigma_m > 0.0, "AlignmentOptions: point_sigma_m must be > 0");
}

// Minimizes sum |to_k - (t + R from_k)|^2: R from the cross-covariance of the centred sets.
Pose2 FitRigidTransform(const Eigen::Matrix2Xd& from, const Eigen::Matrix2Xd& to) {
  Require(from.cols() >= 2 && from.cols() == to.cols(),
          "FitRigidTransform: need >= 2 corresponding columns");
  const Point2 cf = from.rowwise().mean();
  const Point2 ct = to.rowwise().mean();
  double sxx = 0.0, sxy = 0.0;  // sum of dot and cross products of centred pairs
  for (Eigen::Index k = 0; k < from.cols(); ++k) {
    const Point2 a = from.col(k) - cf;
    const Point2 b = to.col(k) - ct;
    sxx += a.dot(b);
    sxy += a.x() * b.y() - a.y() * b.x();
  }
  const double psi = std::atan2(sxy, sxx);
  Pose2 T;
  T.head<2>() = ct - Rotation(psi) * cf;
  T(2) = WrapAngle(psi);
  return T;
}

AlignmentResult AlignConstellations(const Eigen::Matrix2Xd& local_m,
                                    const Eigen::Matrix2Xd& global_m,
                                    const AlignmentOptions& options) {
  options.validate();
  Require(local_m.allFinite() && global_m.allFinite(),
          "AlignConstellations: non-finite feature position");
  AlignmentResult result;
  const int nl = static_cast<int>(local_m.cols());
  const int ng = static_cast<int>(global_m.cols());
  if (nl < options.min_inliers || ng < options.min_inliers) {
    result.reason = "too few features to reach min_inliers";
    return result;
  }
  struct Pair {
    int i, j;
    double length;
  };
  auto pairs_of = [&](const Eigen::Matrix2Xd& pts, bool ordered) {
    std::vector<Pair> out;
    const int n = static_cast<int>(pts.cols());
    for (int i = 0; i < n; ++i) {
      for (int j = ordered ? 0 : i + 1; j < n; ++j) {
        if (i == j) continue;
        const double len = (pts.col(i) - pts.col(j)).norm();
        if (len >= options.min_pair_length_m) out.push_back({i, j, len});
      }
    }
    return out;
  };
  // Local pairs unordered, global pairs ordered: each geometric match is tried both ways.
  const std::vector<Pair> local_pairs = pairs_of(local_m, false);
  std::vector<Pair> global_pairs = pairs_of(global_m, true);
  std::sort(global_pairs.begin(), global_pairs.end(),
            [](const Pair& a, const Pair& b) { return a.length < b.length; });
  std::vector<std::pair<int, int>> compatible;  // (local pair, global pair)
  for (int lp = 0; lp < static_cast<int>(local_pairs.size()); ++lp) {
    const double len = local_pairs[lp].length;
    auto lo = std::lower_bound(global_pairs.begin(), global_pairs.end(),
                               len - options.pair_distance_tolerance_m,
                               [](const Pair& a, double v) { return a.length < v; });
    for (auto it = lo;
         it != global_pairs.end() && it->length <= len + options.pair_distance_tolerance_m; ++it) {
      compatible.emplace_back(lp, static_cast<int>(it - global_pairs.begin()));
    }
  }
  if (static_cast<int>(compatible.size()) > options.max_hypotheses) {
    std::mt19937 rng(options.seed);
    std::shuffle(compatible.begin(), compatible.end(), rng);
    compatible.resize(options.max_hypotheses);
  }
  std::vector<Hypothesis> hyps;
  hyps.reserve(compatible.size());
  for (const auto& [lp, gp] : compatible) {
    Eigen::Matrix2Xd from(2, 2), to(2, 2);
    from << local_m.col(local_pairs[lp].i), local_m.col(local_pairs[lp].j);
    to << global_m.col(global_pairs[gp].i), global_m.col(global_pairs[gp].j);
    const Pose2 T = FitRigidTransform(from, to);
    hyps.push_back(
        {T, static_cast<int>(Inliers(T, local_m, global_m, options.inlier_distance_m).size())});
  }
  result.hypotheses = static_cast<int>(hyps.size());
  if (hyps.empty()) {
    result.reason = "no distance-compatible feature pairs";
    return result;
  }
  const auto best_it =
      std::max_element(hyps.begin(), hyps.end(),
                       [](const Hypothesis& a, const Hypothesis& b) { return a.score < b.score; });
  // Refine on the inliers until the set stops changing (a few iterations at most).
  Pose2 T = best_it->T;
  std::vector<std::pair<int, int>> inl = Inliers(T, local_m, global_m, options.inlier_distance_m);
  for (int iter = 0; iter < 5 && inl.size() >= 2; ++iter) {
    Eigen::Matrix2Xd from(2, inl.size()), to(2, inl.size());
    for (size_t k = 0; k < inl.size(); ++k) {
      from.col(k) = local_m.col(inl[k].first);
      to.col(k) = global_m.col(inl[k].second);
    }
    T = FitRigidTransform(from, to);
    auto next = Inliers(T, local_m, global_m, options.inlier_distance_m);
    if (next == inl) break;
    if (next.size() < inl.size()) break;
    inl = std::move(next);
  }
  result.T_global_local = T;
  result.inliers = static_cast<int>(inl.size());
  result.correspondences = inl;
  // A rival is a hypothesis that puts the winner's matched features somewhere else; one that
  // agrees on them but swings unmatched features around is the same alignment, badly fitted.
  Eigen::Matrix2Xd matched_local(2, inl.size());
  for (size_t k = 0; k < inl.size(); ++k) matched_local.col(k) = local_m.col(inl[k].first);
  const Eigen::Matrix2Xd& probe = inl.empty() ? local_m : matched_local;
  for (const Hypothesis& h : hyps) {
    if (MaxDisplacement(h.T, T, probe) > options.inlier_distance_m) {
      result.runner_up_inliers = std::max(result.runner_up_inliers, h.score);
    }
  }
  // Residual and covariance: Gauss-Newton normal matrix of the point residuals at T.
  double ss = 0.0;
  Eigen::Matrix3d info = Eigen::Matrix3d::Zero();
  for (const auto& [i, j] : inl) {
    Matrix23 J_T;
    const Point2 q = TransformPoint(T, local_m.col(i), &J_T);
    ss += (global_m.col(j) - q).squaredNorm();
    info += J_T.transpose() * J_T;
  }
  result.rms_residual_m = inl.empty() ? 0.0 : std::sqrt(ss / inl.size());
  const double s2 = options.point_sigma_m * options.point_sigma_m;
  // Each correspondence carries the noise of two points (local and global).
  if (std::abs(info.determinant()) > 1e-12) result.covariance = 2.0 * s2 * info.inverse();
  if (result.inliers < options.min_inliers) {
    result.reason = "best hypothesis has " + std::to_string(result.inliers) +
                    " inliers, fewer than " + std::to_string(options.min_inliers);
    return result;
  }
  if (result.inliers - result.runner_up_inliers < options.ambiguity_margin) {
    result.reason = "ambiguous: a different placement has " +
                    std::to_string(result.runner_up_inliers) + " inliers against " +
                    std::to_string(result.inliers);
    return result;
  }
  result.aligned = true;
  return result;
}

}  // namespace cslam
