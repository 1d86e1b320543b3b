#include "cslam/loop_consistency.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

#include "cslam/chi_square.h"
#include "validation.h"

namespace cslam {
namespace {

// Mahalanobis^2 of e against c; +inf when c is not positive definite.
double Mahalanobis2(const Tangent2& e, const Matrix3& c) {
  const Eigen::LLT<Matrix3> llt(c);
  if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
  const double d2 = e.dot(llt.solve(e));
  return std::isfinite(d2) && d2 >= 0.0 ? d2 : std::numeric_limits<double>::infinity();
}

// Covariance of sum_s sign_s E_{node_s} when the signs sum to zero: the edges j carry the
// coefficient c_j = sum of the signs of the nodes at or after j, so the sum is
// sum_j c_j eps_j and its covariance sum_j c_j^2 W_j, piecewise over the sorted nodes.
template <std::size_t N>
Matrix3 SignedDriftCovariance(const OdometryChain& chain,
                              std::array<std::pair<std::size_t, int>, N> terms) {
  std::sort(terms.begin(), terms.end());
  Matrix3 cov = Matrix3::Zero();
  int after = 0;  // sum of the signs of the nodes >= terms[m].first
  for (const auto& t : terms) after += t.second;
  for (std::size_t m = 0; m + 1 < N; ++m) {
    after -= terms[m].second;  // nodes beyond terms[m]: the coefficient of (m, m + 1]
    if (after != 0 && terms[m].first != terms[m + 1].first) {
      cov += static_cast<double>(after * after) *
             chain.DriftCovariance(terms[m].first, terms[m + 1].first);
    }
  }
  return cov;
}

// World-frame covariance of a closure's own noise: Ad(T_from (+) z) Sigma Ad(...)^T.
Matrix3 ClosureNoise(const OdometryChain& from_chain, const LoopClosure2& c) {
  const Matrix3 ad = Adjoint(Compose(from_chain.pose(c.from), c.measurement));
  return ad * c.covariance * ad.transpose();
}

void RequireClosure(const OdometryChain& from_chain, const OdometryChain& to_chain,
                    const LoopClosure2& c) {
  if (c.from >= from_chain.size() || c.to >= to_chain.size()) {
    throw std::out_of_range("loop closure node beyond its chain (" + std::to_string(c.from) +
                            " of " + std::to_string(from_chain.size()) + ", " +
                            std::to_string(c.to) + " of " + std::to_string(to_chain.size()) + ")");
  }
}

// The world-frame error and covariance moved into `frame` (Ad of its inverse), with chi^2.
Consistency InFrame(const Pose2& frame, const Tangent2& e, const Matrix3& cov) {
  const Matrix3 to_local = Adjoint(Inverse(frame));
  Consistency c;
  c.error = to_local * e;
  c.covariance = to_local * cov * to_local.transpose();
  c.covariance = 0.5 * (c.covariance + c.covariance.transpose());
  c.chi2 = Mahalanobis2(c.error, c.covariance);
  return c;
}

}  // namespace

OdometryChain::OdometryChain(const Pose2& origin) {
  if (!origin.allFinite()) throw std::invalid_argument("OdometryChain: origin is not finite");
  poses_.push_back(Pose2(origin.x(), origin.y(), WrapAngle(origin.z())));
  prefix_.push_back(Matrix3::Zero());
}

void OdometryChain::Append(const Pose2& increment, const Matrix3& covariance) {
  if (!increment.allFinite()) throw std::invalid_argument("OdometryChain: increment not finite");
  RequireCovariance(covariance, "OdometryChain: increment covariance", Definiteness::kSemidefinite);
  // The edge's perturbation lives in the new node's frame; Ad of that node carries it to
  // the world frame, where perturbations of successive edges add.
  const Pose2 node = Compose(poses_.back(), increment);
  const Matrix3 ad = Adjoint(node);
  Matrix3 w = ad * covariance * ad.transpose();
  prefix_.push_back(prefix_.back() + 0.5 * (w + w.transpose()));
  poses_.push_back(node);
}

const Pose2& OdometryChain::pose(std::size_t node) const {
  if (node >= poses_.size()) {
    throw std::out_of_range("OdometryChain: node " + std::to_string(node) + " of " +
                            std::to_string(poses_.size()));
  }
  return poses_[node];
}

Matrix3 OdometryChain::DriftCovariance(std::size_t a, std::size_t b) const {
  if (a >= poses_.size() || b >= poses_.size()) {
    throw std::out_of_range("OdometryChain: node beyond the chain");
  }
  return prefix_[std::max(a, b)] - prefix_[std::min(a, b)];
}

Pose2 ClosureFrame(const OdometryChain& from_chain, const OdometryChain& to_chain,
                   const LoopClosure2& closure) {
  RequireClosure(from_chain, to_chain, closure);
  return Compose(Compose(from_chain.pose(closure.from), closure.measurement),
                 Inverse(to_chain.pose(closure.to)));
}

Consistency ChainConsistency(const OdometryChain& chain, const LoopClosure2& closure) {
  const Tangent2 e = Log(ClosureFrame(chain, chain, closure));
  // eps = E_from - E_to + closure noise.
  const Matrix3 cov = SignedDriftCovariance<2>(chain, {{{closure.from, 1}, {closure.to, -1}}}) +
                      ClosureNoise(chain, closure);
  return InFrame(chain.pose(closure.from), e, cov);
}

Consistency PairwiseConsistency(const OdometryChain& from_chain, const OdometryChain& to_chain,
                                const LoopClosure2& a, const LoopClosure2& b) {
  const Pose2 ga = ClosureFrame(from_chain, to_chain, a);
  const Pose2 gb = ClosureFrame(from_chain, to_chain, b);
  const Tangent2 e = Log(Compose(ga, Inverse(gb)));
  Matrix3 cov = ClosureNoise(from_chain, a) + ClosureNoise(from_chain, b);
  if (&from_chain == &to_chain) {
    // eps_a - eps_b = E_from_a - E_to_a - E_from_b + E_to_b (G = identity): one chain.
    cov +=
        SignedDriftCovariance<4>(from_chain, {{{a.from, 1}, {a.to, -1}, {b.from, -1}, {b.to, 1}}});
  } else {
    // Independent chains; the to-chain's drift enters through Ad(G), G estimated by G_a.
    const Matrix3 ad = Adjoint(ga);
    cov += from_chain.DriftCovariance(a.from, b.from) +
           ad * to_chain.DriftCovariance(a.to, b.to) * ad.transpose();
  }
  return InFrame(from_chain.pose(a.from), e, cov);
}

// ---------------------------------------------------------------------------- set

void ConsistentSetOptions::validate() const {
  if (max_nodes < 1) throw std::invalid_argument("ConsistentSetOptions.max_nodes must be >= 1");
}

namespace {

// Minimum vertex cover of one component (local indices; larger index = newer item). Among
// covers of equal size the one whose items are newest wins (larger index sum).
class CoverSearch {
 public:
  CoverSearch(std::vector<std::vector<int>> adjacency, std::int64_t max_nodes)
      : adj_(std::move(adjacency)), max_nodes_(max_nodes), alive_(adj_.size(), 1) {}

  std::vector<int> Solve() {
    std::vector<int> cover;
    Branch(&cover);
    return best_;
  }
  std::int64_t nodes() const { return nodes_; }
  bool budget_hit() const { return budget_hit_; }

 private:
  // The alive vertex of largest degree (ties: the newest) and the alive edge count.
  std::pair<int, int> MaxDegree(int* edges) const {
    int best = -1;
    int best_degree = 0;
    int twice_edges = 0;
    for (int v = static_cast<int>(adj_.size()) - 1; v >= 0; --v) {
      if (!alive_[v]) continue;
      int d = 0;
      for (int u : adj_[v]) d += alive_[u];
      twice_edges += d;
      if (d > best_degree) {
        best_degree = d;
        best = v;
      }
    }
    *edges = twice_edges / 2;
    return {best, best_degree};
  }

  void Offer(const std::vector<int>& cover) {
    long long sum = 0;
    for (int v : cover) sum += v;
    if (!have_best_ || cover.size() < best_.size() ||
        (cover.size() == best_.size() && sum > best_sum_)) {
      best_ = cover;
      best_sum_ = sum;
      have_best_ = true;
    }
  }

  void Greedy(std::vector<int>* cover) {
    std::vector<int> taken;
    for (;;) {
      int edges = 0;
      const auto [v, d] = MaxDegree(&edges);
      if (d == 0) break;
      alive_[v] = 0;
      taken.push_back(v);
      cover->push_back(v);
    }
    Offer(*cover);
    for (int v : taken) {
      alive_[v] = 1;
      cover->pop_back();
    }
  }

  void Branch(std::vector<int>* cover) {
    if (++nodes_ > max_nodes_) {
      budget_hit_ = true;
      Greedy(cover);
      return;
    }
    int edges = 0;
    const auto [v, d] = MaxDegree(&edges);
    if (d == 0) {
      Offer(*cover);
      return;
    }
    // Every vertex covers at most d edges: at least ceil(edges / d) more are needed.
    const std::size_t bound = cover->size() + static_cast<std::size_t>((edges + d - 1) / d);
    if (have_best_ && bound > best_.size()) return;
    // v in the cover (first: the newest, largest-degree vertex goes, the tie-break's choice).
    alive_[v] = 0;
    cover->push_back(v);
    Branch(cover);
    cover->pop_back();
    // v kept: then all of its alive neighbours are in the cover.
    std::vector<int> taken;
    for (int u : adj_[v]) {
      if (alive_[u]) {
        alive_[u] = 0;
        taken.push_back(u);
        cover->push_back(u);
      }
    }
    if (!have_best_ || cover->size() <= best_.size()) Branch(cover);
    for (int u : taken) {
      alive_[u] = 1;
      cover->pop_back();
    }
    alive_[v] = 1;
  }

  std::vector<std::vector<int>> adj_;
  std::int64_t max_nodes_;
  std::vector<char> alive_;
  std::vector<int> best_;
  long long best_sum_ = 0;
  bool have_best_ = false;
  std::int64_t nodes_ = 0;
  bool budget_hit_ = false;
};

}  // namespace

ConsistentSet::ConsistentSet(const ConsistentSetOptions& options) : options_(options) {
  options_.validate();
}

bool ConsistentSet::member(int item) const {
  if (item < 0 || item >= size()) throw std::out_of_range("ConsistentSet: no such item");
  return member_[static_cast<std::size_t>(item)] != 0;
}

std::vector<int> ConsistentSet::members() const {
  std::vector<int> out;
  for (int i = 0; i < size(); ++i) {
    if (member_[static_cast<std::size_t>(i)]) out.push_back(i);
  }
  return out;
}

std::vector<int> ConsistentSet::Add(const std::vector<int>& inconsistent_with) {
  const int n = size();
  std::vector<int> partners(inconsistent_with);
  std::sort(partners.begin(), partners.end());
  partners.erase(std::unique(partners.begin(), partners.end()), partners.end());
  for (int p : partners) {
    if (p < 0 || p >= n) {
      throw std::invalid_argument("ConsistentSet::Add: item " + std::to_string(p) +
                                  " is not an earlier item (size " + std::to_string(n) + ")");
    }
  }
  conflicts_.push_back(partners);
  member_.push_back(0);
  for (int p : partners) conflicts_[static_cast<std::size_t>(p)].push_back(n);
  last_budget_hit_ = false;
  last_nodes_ = 0;
  if (partners.empty()) {
    member_.back() = 1;
    return {n};
  }
  // The component of the new item; only its cover can change.
  std::vector<int> component{n};
  std::vector<char> seen(static_cast<std::size_t>(n + 1), 0);
  seen[static_cast<std::size_t>(n)] = 1;
  for (std::size_t q = 0; q < component.size(); ++q) {
    for (int u : conflicts_[static_cast<std::size_t>(component[q])]) {
      if (!seen[static_cast<std::size_t>(u)]) {
        seen[static_cast<std::size_t>(u)] = 1;
        component.push_back(u);
      }
    }
  }
  std::sort(component.begin(), component.end());
  std::vector<int> local(static_cast<std::size_t>(n + 1), -1);
  for (std::size_t i = 0; i < component.size(); ++i) {
    local[static_cast<std::size_t>(component[i])] = static_cast<int>(i);
  }
  std::vector<std::vector<int>> adjacency(component.size());
  for (std::size_t i = 0; i < component.size(); ++i) {
    for (int u : conflicts_[static_cast<std::size_t>(component[i])]) {
      adjacency[i].push_back(local[static_cast<std::size_t>(u)]);
    }
  }
  CoverSearch search(std::move(adjacency), options_.max_nodes);
  const std::vector<int> cover = search.Solve();
  last_budget_hit_ = search.budget_hit();
  last_nodes_ = search.nodes();
  std::vector<char> in_cover(component.size(), 0);
  for (int v : cover) in_cover[static_cast<std::size_t>(v)] = 1;
  std::vector<int> changed;
  for (std::size_t i = 0; i < component.size(); ++i) {
    const char now = in_cover[i] ? 0 : 1;
    char& was = member_[static_cast<std::size_t>(component[i])];  // 0 for the new item
    if (now != was) {
      changed.push_back(component[i]);
      was = now;
    }
  }
  return changed;
}

// ---------------------------------------------------------------------------- filter

void PairwiseFilterOptions::validate() const {
  if (!(probability > 0.0 && probability < 1.0)) {
    throw std::invalid_argument("PairwiseFilterOptions.probability must be in (0, 1)");
  }
  if (!(chain_probability >= 0.0 && chain_probability < 1.0)) {
    throw std::invalid_argument("PairwiseFilterOptions.chain_probability must be in [0, 1)");
  }
  set.validate();
}

PairwiseConsistencyFilter::PairwiseConsistencyFilter(const PairwiseFilterOptions& options)
    : options_(options),
      gate_((options.validate(), ChiSquareQuantile(options.probability, 3))),
      chain_gate_(options.chain_probability > 0.0 ? ChiSquareQuantile(options.chain_probability, 3)
                                                  : std::numeric_limits<double>::infinity()),
      set_(options.set) {}

int PairwiseConsistencyFilter::AddChain(const Pose2& origin) {
  chains_.emplace_back(origin);
  return num_chains() - 1;
}

const OdometryChain& PairwiseConsistencyFilter::chain(int index) const {
  if (index < 0 || index >= num_chains()) {
    throw std::out_of_range("PairwiseConsistencyFilter: no chain " + std::to_string(index));
  }
  return chains_[static_cast<std::size_t>(index)];
}

void PairwiseConsistencyFilter::AddOdometry(int chain_index, const Pose2& increment,
                                            const Matrix3& covariance) {
  chain(chain_index);  // range check
  chains_[static_cast<std::size_t>(chain_index)].Append(increment, covariance);
}

std::vector<int> PairwiseConsistencyFilter::AddClosure(int from_chain, int to_chain,
                                                       const LoopClosure2& closure) {
  const OdometryChain& cf = chain(from_chain);
  const OdometryChain& ct = chain(to_chain);
  RequireClosure(cf, ct, closure);
  if (!closure.measurement.allFinite()) {
    throw std::invalid_argument("PairwiseConsistencyFilter: closure measurement not finite");
  }
  RequireCovariance(closure.covariance, "PairwiseConsistencyFilter: closure covariance",
                    Definiteness::kSemidefinite);
  Stored s{from_chain, to_chain, closure, -1};
  if (from_chain > to_chain) {
    // (z Exp(eta))^-1 = z^-1 Exp(-Ad(z) eta): the reversed closure's covariance.
    const Matrix3 ad = Adjoint(closure.measurement);
    s = Stored{to_chain, from_chain,
               LoopClosure2{closure.to, closure.from, Inverse(closure.measurement),
                            ad * closure.covariance * ad.transpose()},
               -1};
  }
  const int index = num_closures();
  const OdometryChain& a = chains_[static_cast<std::size_t>(s.from_chain)];
  const OdometryChain& b = chains_[static_cast<std::size_t>(s.to_chain)];
  if (s.from_chain == s.to_chain && ChainConsistency(a, s.closure).chi2 > chain_gate_) {
    items_.push_back(s);
    return {};
  }
  std::vector<int> conflicts;
  for (const Stored& o : items_) {
    if (o.item < 0 || o.from_chain != s.from_chain || o.to_chain != s.to_chain) continue;
    ++pairs_tested_;
    if (!(PairwiseConsistency(a, b, o.closure, s.closure).chi2 <= gate_)) {
      conflicts.push_back(o.item);
    }
  }
  s.item = set_.size();
  items_.push_back(s);
  closure_of_item_.push_back(index);
  std::vector<int> changed;
  for (int item : set_.Add(conflicts)) {
    changed.push_back(closure_of_item_[static_cast<std::size_t>(item)]);
  }
  return changed;
}

bool PairwiseConsistencyFilter::accepted(int closure) const {
  if (closure < 0 || closure >= num_closures()) {
    throw std::out_of_range("PairwiseConsistencyFilter: no closure " + std::to_string(closure));
  }
  const int item = items_[static_cast<std::size_t>(closure)].item;
  return item >= 0 && set_.member(item);
}

}  // namespace cslam
