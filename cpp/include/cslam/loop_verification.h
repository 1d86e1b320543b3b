// Geometric verification of a loop candidate between two laser keyframes.
//
// 1. Correspondences: each keypoint of scan a takes its matches_per_keypoint nearest
//    keypoints of scan b in descriptor space (L2 of the unit shape contexts) that are near
//    enough. More than one, and no ratio test, on purpose: in a corridor or a symmetric
//    room several places look alike, and RANSAC must see every one of them for step 5 to
//    notice the ambiguity rather than trust whichever copy happened to be nearest.
// 2. RANSAC with the minimal SE(2) model: two correspondences (a1, b1), (a2, b2) fix the
//    rotation (the angle from b2 - b1 to a2 - a1) and then the translation
//    t = mean(a) - R mean(b). A pair whose two lengths |a2 - a1| and |b2 - b1| disagree by
//    more than twice the inlier threshold cannot be a rigid motion and is skipped without
//    counting. When the pairs are fewer than max_iterations they are all tried (the answer
//    is then the exact consensus maximum, seed-free); otherwise pairs are drawn by a seeded
//    generator of our own, so a result is reproducible on every platform.
// 3. The best hypothesis is refined by least squares on its inliers (closed-form 2D
//    Procrustes), the inliers recounted, twice more.
// 4. The closure's covariance is that of the least-squares estimate, sigma^2 (J^T J)^-1 with
//    J the Jacobian of the point residuals a_i - (R b_i + t) in (x, y, theta), and sigma^2
//    the residual variance over 2n - 3 degrees of freedom, floored at keypoint_sigma_m^2 (a
//    perfect fit of a few points is luck, not precision).
// 5. Rejection: too few correspondences, fewer inliers than min_inliers, or a second
//    hypothesis whose transform is distinct (it moves one of the best's inlier keypoints by
//    more than distinct_displacement_m) with at least second_hypothesis_ratio times the
//    best's inliers: a corridor with doors at regular spacing, a symmetric room.
//
// Transforms are T_a_b = (x, y, theta): the pose of scan b's sensor frame in scan a's, so a
// point p_b of scan b is a_point = R(theta) p_b + (x, y) (Between(pose_a, pose_b)).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "cslam/place_recognition.h"

namespace cslam {

struct LoopVerificationOptions {
  // Correspondences: descriptor L2 distance at most this (unit descriptors: 0..2).
  double max_descriptor_distance = 1.0;
  // Each keypoint of a keeps this many nearest keypoints of b (within the distance above).
  int matches_per_keypoint = 2;
  // A correspondence is an inlier of a transform when |a - T b| is at most this, metres.
  double inlier_threshold_m = 0.2;
  // The two correspondences of a sample must be at least this far apart in scan a (the
  // rotation from a short baseline is noise), metres.
  double min_sample_separation_m = 0.5;
  // RANSAC samples (all pairs when there are fewer).
  int max_iterations = 1000;
  // Fewer inliers than this after refinement: rejected (see docs/place-recognition.md for
  // how it was chosen).
  int min_inliers = 8;
  // Rejected as ambiguous when a distinct second hypothesis has at least this fraction of
  // the best's inliers (1 or more = off).
  double second_hypothesis_ratio = 0.8;
  // A hypothesis is distinct from the best when it puts one of the best's inlier keypoints
  // more than this away from where the best puts it, metres.
  double distinct_displacement_m = 0.5;
  // Floor of the keypoint position noise in the closure's covariance, metres.
  double keypoint_sigma_m = 0.05;
  std::uint64_t seed = 1;

  void Validate() const;
};

struct Correspondence {
  int a = 0;  // keypoint index in scan a
  int b = 0;  // keypoint index in scan b
  double descriptor_distance = 0.0;
};

enum class LoopVerificationReason {
  kAccepted = 0,
  kTooFewCorrespondences = 1,
  kTooFewInliers = 2,
  kAmbiguous = 3,
};

// "accepted", "too_few_correspondences", "too_few_inliers", "ambiguous".
const char* ToString(LoopVerificationReason reason);

struct LoopVerificationResult {
  bool accepted = false;
  LoopVerificationReason reason = LoopVerificationReason::kTooFewCorrespondences;
  Eigen::Vector3d transform = Eigen::Vector3d::Zero();  // T_a_b: x_m, y_m, theta_rad
  int inliers = 0;         // of the refined best hypothesis (distinct b keypoints)
  int second_inliers = 0;  // of the best hypothesis distinct from it
  Eigen::Vector3d second_transform = Eigen::Vector3d::Zero();
  int correspondences = 0;
  double rms_residual_m = 0.0;                           // over the inliers
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of transform (x, y, theta)
  std::vector<Correspondence> inlier_correspondences;
};

// Nearest neighbours of a's descriptors among b's, filtered as in step 1.
// Throws std::invalid_argument when the descriptor widths differ.
std::vector<Correspondence> MatchDescriptors(const Eigen::Ref<const DescriptorMatrix>& a,
                                             const Eigen::Ref<const DescriptorMatrix>& b,
                                             const LoopVerificationOptions& options = {});

// Steps 2-5 on given correspondences between points_a and points_b (2xN each).
// Throws std::invalid_argument on an index out of range or bad options.
LoopVerificationResult RansacSe2(const Eigen::Ref<const Eigen::Matrix2Xd>& points_a,
                                 const Eigen::Ref<const Eigen::Matrix2Xd>& points_b,
                                 const std::vector<Correspondence>& correspondences,
                                 const LoopVerificationOptions& options = {});

// Steps 1-5 on two keyframes' keypoints.
LoopVerificationResult VerifyLoop(const ScanKeypoints& a, const ScanKeypoints& b,
                                  const LoopVerificationOptions& options = {});

}  // namespace cslam
