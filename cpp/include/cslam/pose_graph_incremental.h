// Incremental pose-graph optimization for online use: nodes and edges are added as they
// arrive and each Update() re-optimizes with a warm start in bounded time.
//
// Strategy: every update solves a local window (the most recent nodes, with their older
// neighbours held fixed as anchors) for a few LM iterations, so its cost depends on the
// window size, not on the graph size; every `global_every` updates a global LM solve,
// time-bounded, spreads loop-closure corrections over the whole graph. Finish() runs the
// global solve to convergence (the batch optimum, warm-started).
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <vector>

#include "cslam/pose_graph.h"

namespace cslam {

struct IncrementalOptions {
  int window_nodes = 25;             // most recent nodes optimized at every update (>= 1)
  int local_max_iterations = 4;      // LM iterations of the local solve (>= 1)
  int global_every = 250;            // updates between global solves (0: only in Finish)
  int global_max_iterations = 10;    // LM iterations of a periodic global solve (>= 1)
  double global_max_seconds = 0.25;  // wall-clock bound of a periodic global solve
  PoseGraphOptions solver;           // tolerances, linear solver, kernels for every solve
  void validate() const;             // throws std::invalid_argument naming the bad field
};

struct UpdateResult {
  bool global = false;              // this update ran the periodic global solve
  std::size_t optimized_nodes = 0;  // nodes free in this update's solve
  PoseGraphSummary summary;         // that solve's summary
};

template <class Group>
class IncrementalPoseGraph {
 public:
  using Pose = typename Group::Pose;
  using Information = typename PoseGraph<Group>::Information;

  explicit IncrementalPoseGraph(const IncrementalOptions& options = {});

  void AddNode(std::int64_t id, const Pose& pose);
  std::size_t AddEdge(std::int64_t from_id, std::int64_t to_id, const Pose& measurement,
                      const Information& information, const RobustLoss& loss = {},
                      EdgeKind kind = EdgeKind::kAuto);
  // Re-optimizes after the nodes and edges added since the last update.
  UpdateResult Update();
  // Global solve to convergence with options().solver.
  PoseGraphSummary Finish();

  const PoseGraph<Group>& graph() const { return graph_; }
  PoseGraph<Group>& mutable_graph() { return graph_; }
  const IncrementalOptions& options() const { return options_; }

 private:
  IncrementalOptions options_;
  PoseGraph<Group> graph_;
  std::deque<std::int64_t> recent_;
  int updates_since_global_ = 0;
};

using IncrementalPoseGraph2 = IncrementalPoseGraph<Se2Group>;
using IncrementalPoseGraph3 = IncrementalPoseGraph<Se3Group>;
extern template class IncrementalPoseGraph<Se2Group>;
extern template class IncrementalPoseGraph<Se3Group>;

}  // namespace cslam
