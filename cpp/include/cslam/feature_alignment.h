// Alignment of a sub-map to the global map by matching feature constellations, for vehicles
// that start at an unknown pose relative to each other (no GPS): docs/algorithms.md,
// "Constellation alignment".
//
// Hypotheses come from pairs of correspondences (i, j) <-> (k, l) whose inter-feature
// distances agree (a rigid transform preserves them); each hypothesis is the rigid transform
// mapping the local pair onto the global pair, scored by how many local features it brings
// within `inlier_distance_m` of a distinct global feature. The best is refined by least
// squares on its inliers and accepted only with at least `min_inliers` inliers AND a clear
// margin over every hypothesis that maps the constellation somewhere else, so symmetric or
// under-determined constellations (fewer than 3 common features) report "not aligned" rather
// than a guess.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "cslam/se2.h"

namespace cslam {

struct AlignmentOptions {
  // A transformed local feature closer than this to a global feature is an inlier (m).
  double inlier_distance_m = 1.0;
  // Two pairs are distance-compatible when their lengths differ by less than this (m).
  double pair_distance_tolerance_m = 1.0;
  // Pairs shorter than this give a poorly defined rotation and are not used (m).
  double min_pair_length_m = 2.0;
  // Fewest inliers for an accepted alignment; with 3 or fewer, chance matches cannot be
  // told from the truth in a cluttered map.
  int min_inliers = 4;
  // The best hypothesis must have at least this many more inliers than any hypothesis that
  // places the local map differently (by more than inlier_distance_m somewhere).
  int ambiguity_margin = 1;
  // At most this many distance-compatible hypotheses are scored; beyond it a random subset
  // (seeded, so results are reproducible) is drawn.
  int max_hypotheses = 50000;
  std::uint32_t seed = 1;
  // Standard deviation of each feature position used for the alignment's covariance (m).
  double point_sigma_m = 0.3;

  void validate() const;
};

struct AlignmentResult {
  bool aligned = false;
  std::string reason;                                    // why not aligned (empty when aligned)
  Pose2 T_global_local = Pose2::Zero();                  // pose of the local frame in G
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of T_global_local, point noise only
  int inliers = 0;
  int runner_up_inliers = 0;  // best score among hypotheses distinct from the winner
  int hypotheses = 0;         // hypotheses scored
  double rms_residual_m = 0.0;
  std::vector<std::pair<int, int>> correspondences;  // (local index, global index) inliers
};

// Finds T_global_local with global ~= T_global_local (+) local. Columns are features.
AlignmentResult AlignConstellations(const Eigen::Matrix2Xd& local_m,
                                    const Eigen::Matrix2Xd& global_m,
                                    const AlignmentOptions& options = AlignmentOptions());

// Least-squares rigid transform (2D Kabsch) mapping `from` columns onto `to` columns.
// Requires at least 2 columns of equal count.
Pose2 FitRigidTransform(const Eigen::Matrix2Xd& from, const Eigen::Matrix2Xd& to);

}  // namespace cslam
