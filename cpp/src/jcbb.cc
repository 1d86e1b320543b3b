#include "jcbb.h"

#include <limits>

#include "cslam/chi_square.h"

namespace cslam {
namespace {

class Search {
 public:
  Search(const std::vector<std::vector<int>>& targets, int num_targets, JointCompatibility* joint,
         const JcbbOptions& options)
      : targets_(targets),
        joint_(joint),
        options_(options),
        levels_(static_cast<int>(targets.size())),
        remaining_(levels_ + 1, 0),
        used_(num_targets, false),
        hypothesis_(levels_, -1) {
    // remaining_[l]: levels from l on that have a candidate, the most pairings still to come.
    for (int l = levels_ - 1; l >= 0; --l)
      remaining_[l] = remaining_[l + 1] + (targets_[l].empty() ? 0 : 1);
    gates_.assign(remaining_[0] + 1, 0.0);
    for (int p = 1; p <= remaining_[0]; ++p)
      gates_[p] = ChiSquareQuantile(options_.joint_probability, 2 * p);
    result_.assignment.assign(levels_, -1);
  }

  JcbbResult Run() {
    Visit(0, 0, 0.0);
    return result_;
  }

 private:
  void Visit(int level, int pairings, double nis) {
    if (stop_) return;
    if (result_.nodes == options_.max_nodes) {
      stop_ = true;
      result_.budget_hit = true;
      return;
    }
    ++result_.nodes;
    if (level == levels_) {
      if (pairings > best_pairings_ || (pairings == best_pairings_ && nis < best_nis_)) {
        best_pairings_ = pairings;
        best_nis_ = nis;
        result_.assignment = hypothesis_;
      }
      return;
    }
    const std::vector<int>& candidates = targets_[level];
    for (int j = 0; j < static_cast<int>(candidates.size()); ++j) {
      const int target = candidates[j];
      if (used_[target]) continue;
      const double joint_nis = joint_->Push(level, j);
      if (joint_nis < gates_[pairings + 1]) {
        used_[target] = true;
        hypothesis_[level] = target;
        Visit(level + 1, pairings + 1, joint_nis);
        hypothesis_[level] = -1;
        used_[target] = false;
      }
      joint_->Pop();
      if (stop_) return;
    }
    // Leave the level unpaired only if that can still tie the best. This is the only bound
    // needed: a paired child can still reach as many pairings as this node (the level had a
    // candidate), and no hypothesis found below this node has more.
    if (pairings + remaining_[level + 1] >= best_pairings_) Visit(level + 1, pairings, nis);
  }

  const std::vector<std::vector<int>>& targets_;
  JointCompatibility* joint_;
  const JcbbOptions& options_;
  const int levels_;
  std::vector<int> remaining_;
  std::vector<double> gates_;  // gates_[p]: the chi-square(2 p) quantile
  std::vector<bool> used_;
  std::vector<int> hypothesis_;
  int best_pairings_ = 0;
  double best_nis_ = std::numeric_limits<double>::infinity();
  bool stop_ = false;
  JcbbResult result_;
};

}  // namespace

JcbbResult JcbbSearch(const std::vector<std::vector<int>>& targets, int num_targets,
                      JointCompatibility* joint, const JcbbOptions& options) {
  return Search(targets, num_targets, joint, options).Run();
}

}  // namespace cslam
