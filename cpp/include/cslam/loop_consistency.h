// Pairwise consistency of SE(2) loop closures and the largest mutually consistent set, the
// idea of pairwise consistency maximization (PCM, Mangelson et al., ICRA 2018): a closure is
// believed only as a member of the largest set of closures that agree with each other.
//
// Agreement of two closures (docs/graph-slam.md, "Pairwise consistency"). Each trajectory is
// a chain of odometry edges, dead-reckoned from its first node (OdometryChain). A closure a
// from node i of chain A to node k of chain B (measurement z, the pose of k in i's frame)
// implies the transform from B's dead-reckoning frame into A's,
//     G_a = T^A_i (+) z (+) (-) T^B_k,
// the identity within one chain when dead reckoning had no drift. A perturbation delta_j of
// edge j (right, as pose-graph edges hold their covariance) moves every later node of its
// chain by the world-frame (left) perturbation Ad(T_j) delta_j, so to first order
//     G_a = Exp(eps_a) G,  eps_a = E^A_i + Ad(T^A_i (+) z) eta_a - Ad(G) E^B_k,
// with E_n the sum of the world-frame perturbations of the edges up to node n and eta_a the
// closure's own noise. Two closures between the same chains agree when
//     e = Log(G_a (+) (-) G_b) ~ eps_a - eps_b
// is small against its covariance: the edges between the closures' endpoints (within one
// chain, the symmetric difference of the two closures' intervals) and both closures' noise.
// The drift covariances are differences of prefix sums, so a test costs O(1).
//
// The largest consistent set is the complement of a minimum vertex cover of the
// inconsistency graph (a clique of the consistency graph is an independent set of its
// complement). Most pairs agree, so that graph is sparse and falls into small components;
// each is covered exactly by branch and bound within a node budget, greedily beyond it.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "cslam/se2.h"

namespace cslam {

// Dead reckoning of one trajectory with the first-order covariance of its drift.
class OdometryChain {
 public:
  explicit OdometryChain(const Pose2& origin = Pose2::Zero());

  // Node size() = last node (+) increment; `covariance` is that of a right perturbation of
  // the increment. Throws std::invalid_argument for non-finite input or a covariance that is
  // not symmetric positive semi-definite.
  void Append(const Pose2& increment, const Matrix3& covariance);

  std::size_t size() const { return poses_.size(); }
  const Pose2& pose(std::size_t node) const;  // throws std::out_of_range
  // World-frame covariance of the drift accumulated by the edges between nodes a and b
  // (either order): sum of Ad(T_j) Sigma_j Ad(T_j)^T over the edges j in (min, max].
  Matrix3 DriftCovariance(std::size_t a, std::size_t b) const;

 private:
  std::vector<Pose2> poses_;
  std::vector<Matrix3> prefix_;  // prefix_[n]: the sum above over the edges up to node n
};

struct LoopClosure2 {
  std::size_t from = 0;                      // node of the `from` chain
  std::size_t to = 0;                        // node of the `to` chain
  Pose2 measurement = Pose2::Zero();         // pose of `to` in the frame of `from`
  Matrix3 covariance = Matrix3::Identity();  // right perturbation of the measurement
};

// G_a above: the transform from the `to` chain's dead-reckoning frame into the `from` one's.
Pose2 ClosureFrame(const OdometryChain& from_chain, const OdometryChain& to_chain,
                   const LoopClosure2& closure);

// A consistency test's error, its first-order covariance and Mahalanobis^2 (3 dof; +inf
// when the covariance is not positive definite), expressed in the frame of the first
// closure's `from` node, where the numbers keep the trajectory's local size.
struct Consistency {
  Tangent2 error = Tangent2::Zero();
  Matrix3 covariance = Matrix3::Zero();
  double chi2 = 0.0;
};

// A closure against the dead reckoning of its own chain: Log(G_a) against the drift between
// its endpoints and its own noise.
Consistency ChainConsistency(const OdometryChain& chain, const LoopClosure2& closure);

// e = Log(G_a (+) (-) G_b) for two closures that both go from `from_chain` to `to_chain`;
// pass the same object twice for closures within one chain (then G = identity, and edges
// both closures span cancel). Throws std::out_of_range for a node beyond its chain.
Consistency PairwiseConsistency(const OdometryChain& from_chain, const OdometryChain& to_chain,
                                const LoopClosure2& a, const LoopClosure2& b);

struct ConsistentSetOptions {
  std::int64_t max_nodes = 20000;  // branch-and-bound nodes per component solve (>= 1)
  void validate() const;           // throws std::invalid_argument
};

// The largest mutually consistent subset of a growing set of items (closures), given which
// pairs are inconsistent. Ties between covers of equal size keep the older items, so a
// decision changes only when a strictly larger consistent set appears.
class ConsistentSet {
 public:
  explicit ConsistentSet(const ConsistentSetOptions& options = {});

  // Adds item size() inconsistent with the listed earlier items and re-solves the component
  // it joins. Returns the items whose membership changed (the new item included when it
  // joined the set). Throws std::invalid_argument for an index that is not earlier.
  std::vector<int> Add(const std::vector<int>& inconsistent_with);

  int size() const { return static_cast<int>(member_.size()); }
  bool member(int item) const;  // throws std::out_of_range
  std::vector<int> members() const;
  // The last solve ran out of its node budget and finished greedily.
  bool last_budget_hit() const { return last_budget_hit_; }
  std::int64_t last_nodes() const { return last_nodes_; }

 private:
  ConsistentSetOptions options_;
  std::vector<std::vector<int>> conflicts_;  // inconsistency graph, adjacency lists
  std::vector<char> member_;
  bool last_budget_hit_ = false;
  std::int64_t last_nodes_ = 0;
};

struct PairwiseFilterOptions {
  // Two closures agree when their Mahalanobis^2 is below the chi-square(3) quantile of
  // this probability.
  double probability = 0.99999;
  // A closure within one chain is also tested against that chain's dead reckoning at the
  // chi-square(3) quantile of this probability, and refused alone if it fails; 0: no test.
  double chain_probability = 0.0;
  ConsistentSetOptions set;
  void validate() const;  // throws std::invalid_argument naming the bad field
};

// Loop closures between the nodes of any number of odometry chains (sessions), filtered
// online: each new closure is tested against every earlier one between the same pair of
// chains, and the largest mutually consistent set is kept.
class PairwiseConsistencyFilter {
 public:
  explicit PairwiseConsistencyFilter(const PairwiseFilterOptions& options = {});

  int AddChain(const Pose2& origin = Pose2::Zero());  // returns the chain's index
  void AddOdometry(int chain, const Pose2& increment, const Matrix3& covariance);
  int num_chains() const { return static_cast<int>(chains_.size()); }
  const OdometryChain& chain(int index) const;  // throws std::out_of_range

  // Adds closure num_closures() from node closure.from of `from_chain` to node closure.to of
  // `to_chain` and returns the closures whose acceptance changed (this one included when it
  // is accepted). Throws std::out_of_range for a chain or node that does not exist yet.
  std::vector<int> AddClosure(int from_chain, int to_chain, const LoopClosure2& closure);

  int num_closures() const { return static_cast<int>(items_.size()); }
  bool accepted(int closure) const;  // throws std::out_of_range
  double gate() const { return gate_; }
  std::int64_t pairs_tested() const { return pairs_tested_; }
  const ConsistentSet& set() const { return set_; }

 private:
  struct Stored {
    int from_chain;
    int to_chain;
    LoopClosure2 closure;  // oriented from the lower chain index to the higher
    int item;              // index in set_, -1 when refused by the chain test
  };
  PairwiseFilterOptions options_;
  double gate_;
  double chain_gate_;
  std::vector<OdometryChain> chains_;
  std::vector<Stored> items_;
  std::vector<int> closure_of_item_;
  ConsistentSet set_;
  std::int64_t pairs_tested_ = 0;
};

}  // namespace cslam
