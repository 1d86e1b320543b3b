#include "jcbb.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <map>
#include <utility>
#include <vector>

namespace cslam {
namespace {

// A joint test whose NIS is the sum of per-pairing costs, with pairs of pairings that are
// jointly incompatible (their sum is +inf). It checks that pushes and pops nest.
class AdditiveJoint : public JointCompatibility {
 public:
  AdditiveJoint(const std::vector<std::vector<int>>& targets,
                const std::vector<std::vector<double>>& costs)
      : targets_(targets), costs_(costs) {}

  void Forbid(int level_a, int target_a, int level_b, int target_b) {
    forbidden_.push_back({{level_a, target_a}, {level_b, target_b}});
  }

  double Push(int level, int index) override {
    const std::pair<int, int> pairing(level, targets_[level][index]);
    double nis = stack_.empty() ? 0.0 : stack_.back().second;
    nis += costs_[level][index];
    for (const auto& f : forbidden_) {
      for (const auto& below : stack_) {
        if ((f.first == below.first && f.second == pairing) ||
            (f.second == below.first && f.first == pairing))
          nis = std::numeric_limits<double>::infinity();
      }
    }
    stack_.emplace_back(pairing, nis);
    return nis;
  }
  void Pop() override {
    ASSERT_FALSE(stack_.empty());
    stack_.pop_back();
  }
  size_t depth() const { return stack_.size(); }

 private:
  const std::vector<std::vector<int>>& targets_;
  const std::vector<std::vector<double>>& costs_;
  std::vector<std::pair<std::pair<int, int>, std::pair<int, int>>> forbidden_;
  std::vector<std::pair<std::pair<int, int>, double>> stack_;  // pairing, NIS with it
};

JcbbResult Search(const std::vector<std::vector<int>>& targets,
                  const std::vector<std::vector<double>>& costs, int num_targets,
                  std::int64_t max_nodes = 1000, AdditiveJoint* joint = nullptr) {
  AdditiveJoint own(targets, costs);
  AdditiveJoint* j = joint != nullptr ? joint : &own;
  JcbbOptions options;
  options.joint_probability = 0.99;  // gates 9.21 (1 pairing), 13.28 (2), 16.81 (3)
  options.max_nodes = max_nodes;
  const JcbbResult r = JcbbSearch(targets, num_targets, j, options);
  EXPECT_EQ(j->depth(), 0u);
  return r;
}

TEST(Jcbb, MostPairingsThenSmallestJointNis) {
  // Both levels can take either target; the crossed assignment has the smaller sum (3 < 6).
  const std::vector<std::vector<int>> targets = {{0, 1}, {0, 1}};
  const std::vector<std::vector<double>> costs = {{1.0, 2.0}, {1.0, 5.0}};
  const JcbbResult r = Search(targets, costs, 2);
  EXPECT_EQ(r.assignment, std::vector<int>({1, 0}));
  EXPECT_FALSE(r.budget_hit);
}

TEST(Jcbb, MorePairingsWinOverASmallerNis) {
  // Level 1's second target costs 8 (joint 8.1 < 13.28): two pairings beat one at 0.1.
  const std::vector<std::vector<int>> targets = {{0}, {0, 1}};
  const std::vector<std::vector<double>> costs = {{0.1}, {0.1, 8.0}};
  EXPECT_EQ(Search(targets, costs, 2).assignment, std::vector<int>({0, 1}));
}

TEST(Jcbb, JointGateAndIncompatibilityLeaveLevelsUnpaired) {
  // Alone above the one-pairing gate (10 > 9.21): unpaired.
  EXPECT_EQ(Search({{0}}, {{10.0}}, 1).assignment, std::vector<int>({-1}));
  // Each pairing passes alone; together they are refused, so the cheaper one stays.
  const std::vector<std::vector<int>> targets = {{0}, {1}};
  const std::vector<std::vector<double>> costs = {{2.0}, {1.0}};
  AdditiveJoint joint(targets, costs);
  joint.Forbid(0, 0, 1, 1);
  EXPECT_EQ(Search(targets, costs, 2, 1000, &joint).assignment, std::vector<int>({-1, 1}));
}

TEST(Jcbb, LevelsWithoutCandidatesStayUnpaired) {
  const std::vector<std::vector<int>> targets = {{}, {0}, {}};
  const std::vector<std::vector<double>> costs = {{}, {1.0}, {}};
  EXPECT_EQ(Search(targets, costs, 1).assignment, std::vector<int>({-1, 0, -1}));
}

TEST(Jcbb, CountsNodesAndStopsAtTheBudget) {
  // One level, one passing candidate: the root and the paired leaf; the unpaired branch
  // cannot tie one pairing and is not visited.
  const JcbbResult two = Search({{0}}, {{1.0}}, 1);
  EXPECT_EQ(two.nodes, 2);
  EXPECT_FALSE(two.budget_hit);
  // A budget of one node expands the root only: nothing found, the stop reported.
  const std::vector<std::vector<int>> targets = {{0, 1}, {0, 1}, {0, 1}};
  const std::vector<std::vector<double>> costs = {{1, 1}, {1, 1}, {1, 1}};
  const JcbbResult one = Search(targets, costs, 2, 1);
  EXPECT_EQ(one.nodes, 1);
  EXPECT_TRUE(one.budget_hit);
  EXPECT_EQ(one.assignment, std::vector<int>({-1, -1, -1}));
  // With a full budget two of the three levels pair (two targets), the first found kept.
  const JcbbResult full = Search(targets, costs, 2);
  EXPECT_FALSE(full.budget_hit);
  EXPECT_EQ(full.assignment, std::vector<int>({0, 1, -1}));
  // A budget between the two keeps the best hypothesis found before the stop.
  const JcbbResult part = Search(targets, costs, 2, 4);
  EXPECT_TRUE(part.budget_hit);
  EXPECT_EQ(part.nodes, 4);
  EXPECT_EQ(part.assignment, std::vector<int>({0, 1, -1}));
}

TEST(Jcbb, EachTargetIsUsedOnce) {
  const std::vector<std::vector<int>> targets = {{0}, {0}, {0}};
  const std::vector<std::vector<double>> costs = {{3.0}, {1.0}, {2.0}};
  // One pairing at most; the smallest NIS (level 1) wins.
  EXPECT_EQ(Search(targets, costs, 1).assignment, std::vector<int>({-1, 0, -1}));
}

}  // namespace
}  // namespace cslam
