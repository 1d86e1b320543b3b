#include "pose_graph_ordering.h"

#include <cholmod.h>

#include <algorithm>
#include <cstdio>
#include <limits>
#include <stdexcept>

namespace cslam {
namespace {

// Below this many node-level flops (2e7 scalar flops for SE(3): a few milliseconds) the
// factorizations of a whole solve cost about what METIS' and NESDIS' analyses do
// (smallGrid3D, 125 nodes: 1.3 ms for the two analyses against 7 factorizations that a
// better ordering could shorten by a fraction): AMD alone.
constexpr double kCheapNodeFlops = 1e5;

int CholmodMethod(NodeOrderingMethod m) {
  switch (m) {
    case NodeOrderingMethod::kAmd:
      return CHOLMOD_AMD;
    case NodeOrderingMethod::kMetis:
      return CHOLMOD_METIS;
    case NodeOrderingMethod::kNesdis:
      return CHOLMOD_NESDIS;
  }
  return CHOLMOD_AMD;
}

// One cholmod_common for the duration of a call; cholmod_finish frees what it holds.
class Common {
 public:
  Common() {
    cholmod_start(&c_);
    c_.supernodal = CHOLMOD_SIMPLICIAL;  // only the permutation and the counts are used
    c_.print = 0;
  }
  ~Common() { cholmod_finish(&c_); }
  Common(const Common&) = delete;
  Common& operator=(const Common&) = delete;
  cholmod_common* get() { return &c_; }

 private:
  cholmod_common c_;
};

}  // namespace

const char* NodeOrderingName(NodeOrderingMethod m) {
  switch (m) {
    case NodeOrderingMethod::kAmd:
      return "amd";
    case NodeOrderingMethod::kMetis:
      return "metis";
    case NodeOrderingMethod::kNesdis:
      return "nesdis";
  }
  return "unknown";
}

NodeOrdering FillReducingOrdering(int n, const std::vector<std::pair<int, int>>& edges,
                                  const std::vector<NodeOrderingMethod>& methods,
                                  bool skip_dissection_when_cheap) {
  if (n <= 0 || methods.empty()) throw std::invalid_argument("ordering: nothing to order");
  // Upper triangle (row <= column) of the node pattern, the diagonal included, by column.
  std::vector<std::vector<int>> rows(static_cast<std::size_t>(n));
  for (int j = 0; j < n; ++j) rows[static_cast<std::size_t>(j)].push_back(j);
  for (const auto& [a, b] : edges) {
    if (a == b || a < 0 || b < 0 || a >= n || b >= n) continue;
    rows[static_cast<std::size_t>(std::max(a, b))].push_back(std::min(a, b));
  }
  std::size_t nnz = 0;
  for (auto& r : rows) {
    std::sort(r.begin(), r.end());
    r.erase(std::unique(r.begin(), r.end()), r.end());
    nnz += r.size();
  }

  Common common;
  cholmod_common* c = common.get();
  cholmod_sparse* A = cholmod_allocate_sparse(
      static_cast<std::size_t>(n), static_cast<std::size_t>(n), nnz, 1, 1, 1, CHOLMOD_PATTERN, c);
  if (A == nullptr) throw std::runtime_error("ordering: CHOLMOD could not allocate");
  int* colp = static_cast<int*>(A->p);
  int* rowi = static_cast<int*>(A->i);
  int k = 0;
  for (int j = 0; j < n; ++j) {
    colp[j] = k;
    for (int i : rows[static_cast<std::size_t>(j)]) rowi[k++] = i;
  }
  colp[n] = k;

  NodeOrdering best;
  double best_flops = std::numeric_limits<double>::infinity();
  for (NodeOrderingMethod m : methods) {
    if (skip_dissection_when_cheap && m != NodeOrderingMethod::kAmd &&
        best.method == NodeOrderingMethod::kAmd && !best.order.empty() &&
        best.factor_flops < std::max(100.0 * static_cast<double>(n), kCheapNodeFlops)) {
      break;
    }
    c->nmethods = 1;
    c->method[0].ordering = CholmodMethod(m);
    c->postorder = 1;
    cholmod_factor* L = cholmod_analyze(A, c);
    if (L == nullptr || c->status < CHOLMOD_OK) {
      if (L != nullptr) cholmod_free_factor(&L, c);
      continue;  // e.g. METIS missing from this CHOLMOD: the other methods still count
    }
    char text[48];
    std::snprintf(text, sizeof(text), "%s%s:%.3g", best.candidates.empty() ? "" : " ",
                  NodeOrderingName(m), c->fl);
    best.candidates += text;
    if (c->fl < best_flops) {
      best_flops = c->fl;
      best.method = m;
      best.factor_flops = c->fl;
      best.factor_nonzeros = c->lnz;
      const int* perm = static_cast<const int*>(L->Perm);
      best.order.assign(perm, perm + n);
    }
    cholmod_free_factor(&L, c);
  }
  cholmod_free_sparse(&A, c);
  if (best.order.empty()) throw std::runtime_error("ordering: CHOLMOD's analysis failed");
  return best;
}

}  // namespace cslam
