// Fill-reducing elimination orderings of a pose graph's nodes for the sparse Cholesky of
// its normal equations (internal to the pose-graph solver).
//
// The normal equations have one dense kDof x kDof block per node and per edge, so the
// node graph is the block pattern of J^T J: an ordering of the nodes is a block ordering
// of the matrix, and CHOLMOD's symbolic analysis of the node graph predicts the fill and
// the flops of the scalar factorization (times kDof^2 and kDof^3). Minimum degree (AMD)
// suits long thin graphs (a trajectory with local loops); nested dissection (METIS) wins
// on graphs with wide separators, a 3D torus or a sphere of rings, where AMD's fill grows.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace cslam {

enum class NodeOrderingMethod { kAmd, kMetis, kNesdis };

struct NodeOrdering {
  std::vector<int> order;  // order[k] = the node eliminated k-th
  NodeOrderingMethod method = NodeOrderingMethod::kAmd;
  double factor_nonzeros = 0.0;  // nnz(L) of the node-level factor
  double factor_flops = 0.0;     // flops of the node-level simplicial factorization
  std::string candidates;        // every method tried with its flops, e.g. "amd:1.2e+08 ..."
};

const char* NodeOrderingName(NodeOrderingMethod m);

// Orders nodes 0..n-1 joined by `edges` (pairs of node indices, any order, repeats fine)
// with each of `methods` and returns the ordering with the fewest predicted flops. With
// `skip_dissection_when_cheap`, METIS and NESDIS are tried only when AMD's factorization
// costs more than 100 node-level flops per node and 1e5 in all: below that one
// factorization is cheaper than a nested-dissection analysis (a few microseconds per
// node), as on 2D trajectories, or the whole graph is so small that the analyses cost
// what the factorizations do (smallGrid3D).
// Throws std::runtime_error if CHOLMOD fails.
NodeOrdering FillReducingOrdering(int n, const std::vector<std::pair<int, int>>& edges,
                                  const std::vector<NodeOrderingMethod>& methods,
                                  bool skip_dissection_when_cheap = false);

}  // namespace cslam
