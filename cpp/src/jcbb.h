// Joint compatibility branch and bound (Neira & Tardos, IEEE T-RA 17(6), 2001): the one
// search behind EKF-SLAM's scan association and sub-map fusion's duplicate association.
//
// Levels (observations, or local features) are visited depth first in order; at each level
// the search pairs the level with one of its individually compatible candidate targets
// (features, or pool entries), each target used at most once, or leaves it unpaired. A
// hypothesis of p pairings is kept only while its joint NIS is below the chi-square(2p)
// quantile of `joint_probability`. The best hypothesis has the most pairings, then the
// smallest joint NIS. What the joint NIS is comes from the user (JointCompatibility): the
// EKF grows a Cholesky factor of the joint innovation covariance by one block per pairing,
// fusion refactors the joint constraint covariance of the whole hypothesis.
#pragma once

#include <cstdint>
#include <vector>

namespace cslam {

// The user's joint test. The search calls Push for a pairing, then exactly one Pop before
// the next Push at the same depth; pushes nest as the hypothesis grows.
class JointCompatibility {
 public:
  virtual ~JointCompatibility() = default;
  // Adds candidate `index` of `level` (its position in that level's target list) to the
  // hypothesis and returns the joint NIS with it; +inf when the joint covariance is not
  // positive definite (the pairing is then refused like one that fails the gate).
  virtual double Push(int level, int index) = 0;
  virtual void Pop() = 0;
};

struct JcbbOptions {
  double joint_probability = 0.99;  // of the chi-square(2 p) gate on p pairings
  // The search stops after expanding this many nodes and keeps the best hypothesis so far
  // (EkfSlamOptions and FusionOptions set it from their own jcbb_max_nodes).
  std::int64_t max_nodes = 200000;
};

struct JcbbResult {
  std::vector<int> assignment;  // per level: the target paired with it, or -1
  std::int64_t nodes = 0;       // nodes expanded (<= max_nodes)
  bool budget_hit = false;      // the search stopped at max_nodes
};

// targets[l] lists level l's candidate targets (0 <= target < num_targets) in the order to
// try them (best first finds a good bound early).
JcbbResult JcbbSearch(const std::vector<std::vector<int>>& targets, int num_targets,
                      JointCompatibility* joint, const JcbbOptions& options);

}  // namespace cslam
