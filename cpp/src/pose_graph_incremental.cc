#include "cslam/pose_graph_incremental.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "validation.h"

namespace cslam {

void IncrementalOptions::validate() const {
  if (window_nodes < 1) throw std::invalid_argument("IncrementalOptions.window_nodes must be >= 1");
  if (local_max_iterations < 1) {
    throw std::invalid_argument("IncrementalOptions.local_max_iterations must be >= 1");
  }
  if (global_every < 0) throw std::invalid_argument("IncrementalOptions.global_every must be >= 0");
  if (global_max_iterations < 1) {
    throw std::invalid_argument("IncrementalOptions.global_max_iterations must be >= 1");
  }
  RequirePositive(global_max_seconds, "IncrementalOptions.global_max_seconds");
  solver.validate();
}

template <class G>
IncrementalPoseGraph<G>::IncrementalPoseGraph(const IncrementalOptions& options)
    : options_(options) {
  options_.validate();
}

template <class G>
void IncrementalPoseGraph<G>::AddNode(std::int64_t id, const Pose& pose) {
  graph_.AddNode(id, pose);
  recent_.push_back(id);
  while (recent_.size() > static_cast<std::size_t>(options_.window_nodes)) recent_.pop_front();
}

template <class G>
std::size_t IncrementalPoseGraph<G>::AddEdge(std::int64_t from_id, std::int64_t to_id,
                                             const Pose& measurement,
                                             const Information& information, const RobustLoss& loss,
                                             EdgeKind kind) {
  const std::size_t k = graph_.AddEdge(from_id, to_id, measurement, information, loss, kind);
  return k;
}

template <class G>
UpdateResult IncrementalPoseGraph<G>::Update() {
  UpdateResult result;
  ++updates_since_global_;
  if (options_.global_every > 0 && updates_since_global_ >= options_.global_every) {
    PoseGraphOptions o = options_.solver;
    o.max_iterations = options_.global_max_iterations;
    o.max_solve_seconds = std::min(o.max_solve_seconds, options_.global_max_seconds);
    result.summary = graph_.Optimize(o);
    result.global = true;
    result.optimized_nodes = graph_.num_nodes();
    updates_since_global_ = 0;
    return result;
  }
  PoseGraphOptions o = options_.solver;
  o.max_iterations = options_.local_max_iterations;
  const std::vector<std::int64_t> window(recent_.begin(), recent_.end());
  result.summary = graph_.OptimizeSubset(window, o);
  result.optimized_nodes = window.size();
  return result;
}

template <class G>
PoseGraphSummary IncrementalPoseGraph<G>::Finish() {
  updates_since_global_ = 0;
  return graph_.Optimize(options_.solver);
}

template class IncrementalPoseGraph<Se2Group>;
template class IncrementalPoseGraph<Se3Group>;

}  // namespace cslam
