#include "cslam/submap_fusion.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>
#include <unordered_map>
#include <unordered_set>

#include "jcbb.h"
#include "validation.h"

namespace cslam {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

// One state entry that a local feature may be a duplicate of.
struct PoolEntry {
  int index;  // state index of the 2-vector in the aggregated transformed state
  std::int64_t label;
};

// Joint Mahalanobis distance of a set of pairs (a_k, b_k): d = [Y_a - Y_b], S = C P C^T.
double JointChi2(const VectorXd& y, const MatrixXd& p,
                 const std::vector<std::pair<int, int>>& pairs, double jitter) {
  const int m = static_cast<int>(pairs.size());
  if (m == 0) return 0.0;
  VectorXd r(2 * m);
  MatrixXd s(2 * m, 2 * m);
  for (int i = 0; i < m; ++i) {
    const auto [ai, bi] = pairs[i];
    r.segment<2>(2 * i) = y.segment<2>(ai) - y.segment<2>(bi);
    for (int j = 0; j < m; ++j) {
      const auto [aj, bj] = pairs[j];
      s.block<2, 2>(2 * i, 2 * j) = p.block<2, 2>(ai, aj) - p.block<2, 2>(ai, bj) -
                                    p.block<2, 2>(bi, aj) + p.block<2, 2>(bi, bj);
    }
  }
  s.diagonal().array() += jitter;
  Eigen::LDLT<MatrixXd> ldlt(s);
  if (ldlt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
  return r.dot(ldlt.solve(r));
}

double PairChi2(const VectorXd& y, const MatrixXd& p, int a, int b, double jitter) {
  const Eigen::Vector2d d = y.segment<2>(a) - y.segment<2>(b);
  Eigen::Matrix2d s =
      p.block<2, 2>(a, a) - p.block<2, 2>(a, b) - p.block<2, 2>(b, a) + p.block<2, 2>(b, b);
  s.diagonal().array() += jitter;
  const double det = s.determinant();
  if (!(det > 0.0)) return std::numeric_limits<double>::infinity();
  return d.dot(s.inverse() * d);
}

// JCBB's joint test for fusion: the joint Mahalanobis distance of the hypothesis's pairs,
// refactored whole at each push. Level l is the local feature at state index features[l];
// its targets are pool entries, paired by their state index.
class JointPairs : public JointCompatibility {
 public:
  JointPairs(const VectorXd& y, const MatrixXd& p, const std::vector<int>& features,
             const std::vector<std::vector<int>>& candidates, const std::vector<PoolEntry>& pool,
             double jitter)
      : y_(y), p_(p), features_(features), candidates_(candidates), pool_(pool), jitter_(jitter) {}

  double Push(int level, int index) override {
    pairs_.emplace_back(features_[level], pool_[candidates_[level][index]].index);
    return JointChi2(y_, p_, pairs_, jitter_);
  }
  void Pop() override { pairs_.pop_back(); }

 private:
  const VectorXd& y_;
  const MatrixXd& p_;
  const std::vector<int>& features_;
  const std::vector<std::vector<int>>& candidates_;
  const std::vector<PoolEntry>& pool_;
  const double jitter_;
  std::vector<std::pair<int, int>> pairs_;
};

// J_q P_L J_q^T for the block-diagonal J_q of TransformLocalState, in O(n^2): J_q is
// diag(J_pose, R, ..., R) with R = R(psi_o) and J_pose = d(o (+) x)/dx = diag(R, 1), so
// every 2-row block of P_L is rotated from the left and every 2-column block from the right.
MatrixXd RotateLocalCovariance(double origin_psi_rad, const MatrixXd& p_local) {
  const Matrix2 R = Rotation(origin_psi_rad);
  MatrixXd out = p_local;
  const Eigen::Index n = out.rows();
  // Rows: positions at 0, features at 3, 5, ...; the yaw row (2) is unchanged.
  out.topRows<2>() = R * out.topRows<2>();
  for (Eigen::Index k = 3; k < n; k += 2) out.middleRows<2>(k) = R * out.middleRows<2>(k);
  out.leftCols<2>() = out.leftCols<2>() * R.transpose();
  for (Eigen::Index k = 3; k < n; k += 2)
    out.middleCols<2>(k) = out.middleCols<2>(k) * R.transpose();
  return out;
}

double PositionTrace(const MatrixXd& p, int index) {
  return p(index, index) + p(index + 1, index + 1);
}

}  // namespace

void LocalMap::validate() const {
  const int n = num_features();
  const int dim = 3 + 2 * n;
  Require(static_cast<int>(feature_ids.size()) == n,
          "LocalMap: feature_ids has " + std::to_string(feature_ids.size()) + " entries for " +
              std::to_string(n) + " features");
  Require(covariance.rows() == dim && covariance.cols() == dim,
          "LocalMap: covariance must be " + std::to_string(dim) + "x" + std::to_string(dim) +
              ", got " + std::to_string(covariance.rows()) + "x" +
              std::to_string(covariance.cols()));
  Require(pose.allFinite() && features_m.allFinite(), "LocalMap: non-finite pose or feature");
  // Local maps may arrive quantized over the link: the diagonal test, not an LDLT.
  RequireCovariance(covariance, "LocalMap: covariance", Definiteness::kNonNegativeDiagonal);
}

VectorXd TransformLocalState(const Pose2& origin, const VectorXd& local_state,
                             MatrixXd* J_out_origin, MatrixXd* J_out_local) {
  Require(local_state.size() >= 3 && (local_state.size() - 3) % 2 == 0,
          "TransformLocalState: local state must be [pose (3), features (2 each)]");
  const Eigen::Index dim = local_state.size();
  const Eigen::Index n = (dim - 3) / 2;
  VectorXd out(dim);
  if (J_out_origin) J_out_origin->setZero(dim, 3);
  if (J_out_local) J_out_local->setZero(dim, dim);
  Matrix3 J_o, J_x;
  out.head<3>() = Compose(origin, local_state.head<3>(), &J_o, &J_x);
  if (J_out_origin) J_out_origin->topRows<3>() = J_o;
  if (J_out_local) J_out_local->topLeftCorner<3, 3>() = J_x;
  for (Eigen::Index k = 0; k < n; ++k) {
    Matrix23 J_p_o;
    Matrix2 J_p_m;
    out.segment<2>(3 + 2 * k) =
        TransformPoint(origin, local_state.segment<2>(3 + 2 * k), &J_p_o, &J_p_m);
    if (J_out_origin) J_out_origin->middleRows<2>(3 + 2 * k) = J_p_o;
    if (J_out_local) J_out_local->block<2, 2>(3 + 2 * k, 3 + 2 * k) = J_p_m;
  }
  return out;
}

void FusionPolicy::validate() const {
  Require(every_ns >= 0, "FusionPolicy: every_ns must be >= 0 (0 disables)");
  Require(NonNegative(every_distance_m),
          "FusionPolicy: every_distance_m must be finite and >= 0 (0 disables)");
  Require(every_features >= 0, "FusionPolicy: every_features must be >= 0 (0 disables)");
}

bool FusionPolicy::Due(std::int64_t now_ns, std::int64_t last_fusion_ns,
                       double distance_in_submap_m, int local_features) const {
  if (every_ns > 0 && now_ns - last_fusion_ns >= every_ns) return true;
  if (every_distance_m > 0.0 && distance_in_submap_m >= every_distance_m) return true;
  if (every_features > 0 && local_features >= every_features) return true;
  return false;
}

void FusionOptions::validate() const {
  Require(Positive(gate_chi2), "FusionOptions: gate_chi2 must be > 0");
  Require(Probability(jcbb_joint_probability),
          "FusionOptions: jcbb_joint_probability must be in (0, 1)");
  Require(jcbb_max_nodes >= 1, "FusionOptions: jcbb_max_nodes must be >= 1");
  Require(std::isfinite(known_id_reject_chi2), "FusionOptions: known_id_reject_chi2 not finite");
  Require(NonNegative(innovation_jitter_m2), "FusionOptions: innovation_jitter_m2 must be >= 0");
  Require(psd_tolerance >= 0.0, "FusionOptions: psd_tolerance must be >= 0");
}

SubmapFusion::SubmapFusion(const FusionOptions& options) : options_(options) {
  options_.validate();
}

int SubmapFusion::OriginIndex(int vehicle_id) const {
  for (size_t i = 0; i < vehicle_ids_.size(); ++i) {
    if (vehicle_ids_[i] == vehicle_id) return 3 * static_cast<int>(i);
  }
  throw std::invalid_argument("SubmapFusion: unknown vehicle id " + std::to_string(vehicle_id));
}

void SubmapFusion::AddVehicle(int vehicle_id, const Pose2& origin,
                              const Matrix3& origin_covariance) {
  for (int v : vehicle_ids_) {
    Require(v != vehicle_id,
            "SubmapFusion: vehicle " + std::to_string(vehicle_id) + " is already registered");
  }
  Require(origin.allFinite(), "SubmapFusion::AddVehicle: non-finite origin");
  RequireCovariance(origin_covariance, "SubmapFusion::AddVehicle: origin covariance",
                    Definiteness::kNonNegativeDiagonal);
  // The new origin goes after the existing ones, before the features.
  const int n_origins = 3 * static_cast<int>(vehicle_ids_.size());
  const int n_old = static_cast<int>(state_.size());
  const int n_feat = n_old - n_origins;
  VectorXd x(n_old + 3);
  MatrixXd p = MatrixXd::Zero(n_old + 3, n_old + 3);
  x.head(n_origins) = state_.head(n_origins);
  x.segment<3>(n_origins) = origin;
  x.segment<3>(n_origins)(2) = WrapAngle(origin(2));
  x.tail(n_feat) = state_.tail(n_feat);
  p.topLeftCorner(n_origins, n_origins) = covariance_.topLeftCorner(n_origins, n_origins);
  p.topRightCorner(n_origins, n_feat) = covariance_.topRightCorner(n_origins, n_feat);
  p.bottomLeftCorner(n_feat, n_origins) = covariance_.bottomLeftCorner(n_feat, n_origins);
  p.bottomRightCorner(n_feat, n_feat) = covariance_.bottomRightCorner(n_feat, n_feat);
  p.block<3, 3>(n_origins, n_origins) = origin_covariance;
  state_ = std::move(x);
  covariance_ = std::move(p);
  vehicle_ids_.push_back(vehicle_id);
}

Eigen::Matrix2Xd SubmapFusion::FeaturePositions() const {
  Eigen::Matrix2Xd out(2, num_features());
  for (int k = 0; k < num_features(); ++k) out.col(k) = state_.segment<2>(FeatureIndex(k));
  return out;
}

int SubmapFusion::MarginalizeFeatures(const std::vector<std::int64_t>& labels) {
  const std::unordered_set<std::int64_t> drop(labels.begin(), labels.end());
  std::vector<int> kept;
  std::vector<std::int64_t> kept_ids;
  const int n_origins = 3 * static_cast<int>(vehicle_ids_.size());
  for (int i = 0; i < n_origins; ++i) kept.push_back(i);
  for (int k = 0; k < num_features(); ++k) {
    if (feature_ids_[k] >= 0 && drop.count(feature_ids_[k])) continue;
    kept.push_back(FeatureIndex(k));
    kept.push_back(FeatureIndex(k) + 1);
    kept_ids.push_back(feature_ids_[k]);
  }
  const int removed = num_features() - static_cast<int>(kept_ids.size());
  if (removed == 0) return 0;
  const int n = static_cast<int>(kept.size());
  VectorXd x(n);
  MatrixXd p(n, n);
  for (int r = 0; r < n; ++r) x(r) = state_(kept[r]);
  for (int c = 0; c < n; ++c) {
    for (int r = 0; r < n; ++r) p(r, c) = covariance_(kept[r], kept[c]);
  }
  state_ = std::move(x);
  covariance_ = std::move(p);
  feature_ids_ = std::move(kept_ids);
  return removed;
}

GlobalPose SubmapFusion::VehicleGlobalPose(const LocalMap& local_map) const {
  Require(local_map.covariance.rows() >= 3 && local_map.covariance.cols() >= 3,
          "VehicleGlobalPose: local covariance must hold at least the 3x3 pose block");
  const int oi = OriginIndex(local_map.vehicle_id);
  Matrix3 J_o, J_x;
  GlobalPose out;
  out.pose = Compose(state_.segment<3>(oi), local_map.pose, &J_o, &J_x);
  out.covariance = J_o * covariance_.block<3, 3>(oi, oi) * J_o.transpose() +
                   J_x * local_map.covariance.topLeftCorner<3, 3>() * J_x.transpose();
  return out;
}

FusionSummary SubmapFusion::Fuse(const std::vector<LocalMap>& maps) {
  const auto t0 = std::chrono::steady_clock::now();
  Require(!maps.empty(), "SubmapFusion::Fuse: no local maps given");
  std::vector<int> origin_index(maps.size());
  for (size_t i = 0; i < maps.size(); ++i) {
    maps[i].validate();
    origin_index[i] = OriginIndex(maps[i].vehicle_id);
    for (size_t j = 0; j < i; ++j) {
      Require(maps[j].vehicle_id != maps[i].vehicle_id,
              "SubmapFusion::Fuse: vehicle " + std::to_string(maps[i].vehicle_id) + " given twice");
    }
  }

  // 1-2. Aggregated, transformed state Y = [X_G; Y_1; ...] and its covariance, by blocks.
  const int n_g = static_cast<int>(state_.size());
  std::vector<int> offset(maps.size());
  int n_total = n_g;
  for (size_t i = 0; i < maps.size(); ++i) {
    offset[i] = n_total;
    n_total += 3 + 2 * maps[i].num_features();
  }
  VectorXd y(n_total);
  MatrixXd p(n_total, n_total);
  y.head(n_g) = state_;
  p.topLeftCorner(n_g, n_g) = covariance_;
  std::vector<MatrixXd> J_o(maps.size());
  for (size_t i = 0; i < maps.size(); ++i) {
    const LocalMap& lm = maps[i];
    const int dim = 3 + 2 * lm.num_features();
    VectorXd local(dim);
    local.head<3>() = lm.pose;
    for (int k = 0; k < lm.num_features(); ++k) local.segment<2>(3 + 2 * k) = lm.features_m.col(k);
    y.segment(offset[i], dim) =
        TransformLocalState(state_.segment<3>(origin_index[i]), local, &J_o[i], nullptr);
    // Cross-covariance with X_G flows only through o_i: J_o P_G(o_i, :).
    p.block(offset[i], 0, dim, n_g) = J_o[i] * covariance_.middleRows(origin_index[i], 3);
    p.block(0, offset[i], n_g, dim) = p.block(offset[i], 0, dim, n_g).transpose();
    for (size_t j = 0; j <= i; ++j) {
      const int dim_j = 3 + 2 * maps[j].num_features();
      MatrixXd block =
          J_o[i] * covariance_.block<3, 3>(origin_index[i], origin_index[j]) * J_o[j].transpose();
      if (i == j) {
        block += RotateLocalCovariance(state_(origin_index[i] + 2), lm.covariance);
        block = 0.5 * (block + block.transpose()).eval();  // exact symmetry of the small block
      }
      p.block(offset[i], offset[j], dim, dim_j) = block;
      if (i != j) p.block(offset[j], offset[i], dim_j, dim) = block.transpose();
    }
  }
  // Each block above is written together with its transpose, so P is symmetric up to the
  // rounding of J_o P_oo J_o^T; the update below reads the lower triangle only and rewrites
  // the upper from it, so no extra pass over the (possibly large) matrix is spent here.

  // 3. Association against a pool: global features, then features of earlier maps that
  // matched nothing (so a feature new to G but seen by two vehicles is kept once).
  FusionSummary summary;
  std::vector<PoolEntry> pool;
  std::unordered_map<std::int64_t, int> pool_by_label;
  const int n_origins = 3 * static_cast<int>(vehicle_ids_.size());
  for (int k = 0; k < num_features(); ++k) {
    pool.push_back({n_origins + 2 * k, feature_ids_[k]});
    if (feature_ids_[k] >= 0) pool_by_label[feature_ids_[k]] = static_cast<int>(pool.size()) - 1;
  }
  std::vector<std::pair<int, int>> pairs;  // (removed index, kept index) in Y
  std::vector<std::vector<bool>> matched(maps.size());
  const bool use_labels = options_.association == FusionOptions::Association::kKnownIds;
  const double jitter = options_.innovation_jitter_m2;
  for (size_t i = 0; i < maps.size(); ++i) {
    const LocalMap& lm = maps[i];
    const int n = lm.num_features();
    matched[i].assign(n, false);
    std::vector<bool> pool_used(pool.size(), false);
    std::vector<int> gated_features;
    std::vector<std::vector<int>> gated_candidates;  // pool indices
    for (int k = 0; k < n; ++k) {
      const int a = offset[i] + 3 + 2 * k;
      const std::int64_t label = lm.feature_ids[k];
      if (use_labels && label >= 0) {
        const auto it = pool_by_label.find(label);
        if (it == pool_by_label.end()) continue;
        const int b = pool[it->second].index;
        const double chi2 = PairChi2(y, p, a, b, jitter);
        if (options_.known_id_reject_chi2 > 0.0 && label >= options_.known_id_reject_min_label &&
            chi2 > options_.known_id_reject_chi2) {
          ++summary.known_id_rejected;
          matched[i][k] = true;  // refused: dropped (marginalized), neither fused nor added
          continue;
        }
        pairs.emplace_back(a, b);
        pool_used[it->second] = true;
        matched[i][k] = true;
        continue;
      }
      std::vector<int> cands;
      for (size_t e = 0; e < pool.size(); ++e) {
        if (use_labels && pool[e].label >= 0 && label >= 0) continue;
        if (PairChi2(y, p, a, pool[e].index, jitter) < options_.gate_chi2) {
          cands.push_back(static_cast<int>(e));
        }
      }
      if (!cands.empty()) {
        gated_features.push_back(k);
        gated_candidates.push_back(std::move(cands));
      }
    }
    // Pairs must also be jointly compatible: each pair's gate is as wide as the vehicle's
    // origin uncertainty (0.6 m after a DVL dropout), so a spurious feature (a false corner on
    // an occluded edge) can gate with a true one that lies 0.7 m away while another pair of the
    // same sub-map puts the vehicle 0.1 m from its feature; only the joint test sees that the
    // two pairs disagree on where the vehicle is. With two or more gated features all of them
    // go to JCBB; a lone gated feature has nothing to be checked against and is taken when it
    // is unambiguous (one candidate, wanted by no other feature).
    const bool joint = gated_features.size() >= 2;
    std::map<int, int> demand;
    for (const auto& c : gated_candidates) {
      for (int e : c) ++demand[e];
    }
    std::vector<int> contested_features;
    std::vector<std::vector<int>> contested_candidates;
    for (size_t g = 0; g < gated_features.size(); ++g) {
      const auto& c = gated_candidates[g];
      const int k = gated_features[g];
      if (!joint && c.size() == 1 && demand[c[0]] == 1 && !pool_used[c[0]]) {
        pairs.emplace_back(offset[i] + 3 + 2 * k, pool[c[0]].index);
        pool_used[c[0]] = true;
        matched[i][k] = true;
      } else {
        std::vector<int> free_c;
        for (int e : c) {
          if (!pool_used[e]) free_c.push_back(e);
        }
        if (!free_c.empty()) {
          contested_features.push_back(offset[i] + 3 + 2 * k);
          contested_candidates.push_back(std::move(free_c));
        }
      }
    }
    if (!contested_features.empty()) {
      JointPairs joint(y, p, contested_features, contested_candidates, pool, jitter);
      JcbbOptions jcbb;
      jcbb.joint_probability = options_.jcbb_joint_probability;
      jcbb.max_nodes = options_.jcbb_max_nodes;
      const JcbbResult best =
          JcbbSearch(contested_candidates, static_cast<int>(pool.size()), &joint, jcbb);
      summary.jcbb_nodes += static_cast<int>(best.nodes);
      for (size_t l = 0; l < contested_features.size(); ++l) {
        if (best.assignment[l] < 0) continue;
        pairs.emplace_back(contested_features[l], pool[best.assignment[l]].index);
        matched[i][(contested_features[l] - offset[i] - 3) / 2] = true;
      }
    }
    // Features of this map that matched nothing become pool entries for later maps.
    for (int k = 0; k < n; ++k) {
      if (matched[i][k]) continue;
      pool.push_back({offset[i] + 3 + 2 * k, lm.feature_ids[k]});
      if (lm.feature_ids[k] >= 0 && !pool_by_label.count(lm.feature_ids[k])) {
        pool_by_label[lm.feature_ids[k]] = static_cast<int>(pool.size()) - 1;
      }
    }
  }

  // Kept states: origins (fused vehicles take their global pose), old features, new features.
  std::vector<int> kept;
  kept.reserve(n_total);
  std::vector<std::int64_t> new_ids = feature_ids_;
  for (size_t v = 0; v < vehicle_ids_.size(); ++v) {
    int idx = 3 * static_cast<int>(v);
    for (size_t i = 0; i < maps.size(); ++i) {
      if (maps[i].vehicle_id == vehicle_ids_[v]) idx = offset[i];
    }
    for (int d = 0; d < 3; ++d) kept.push_back(idx + d);
  }
  for (int k = 0; k < num_features(); ++k) {
    kept.push_back(n_origins + 2 * k);
    kept.push_back(n_origins + 2 * k + 1);
  }
  for (size_t i = 0; i < maps.size(); ++i) {
    for (int k = 0; k < maps[i].num_features(); ++k) {
      if (matched[i][k]) continue;
      kept.push_back(offset[i] + 3 + 2 * k);
      kept.push_back(offset[i] + 4 + 2 * k);
      new_ids.push_back(maps[i].feature_ids[k]);
      ++summary.features_added;
    }
  }
  const int n_kept = static_cast<int>(kept.size());
  VectorXd diag_before(n_kept);
  for (int r = 0; r < n_kept; ++r) diag_before(r) = p(kept[r], kept[r]);
  MatrixXd p_before_kept;
  if (options_.check_psd) {
    p_before_kept.resize(n_kept, n_kept);
    for (int r = 0; r < n_kept; ++r) {
      for (int c = 0; c < n_kept; ++c) p_before_kept(r, c) = p(kept[r], kept[c]);
    }
  }
  for (size_t i = 0; i < maps.size(); ++i) {
    summary.position_trace_before_m2.push_back(PositionTrace(p, offset[i]));
  }

  // 4-5. Constraint update with C = [.. I .. -I ..] per pair, b = 0.
  const int m = static_cast<int>(pairs.size());
  summary.duplicates_found = m;
  if (m > 0) {
    MatrixXd pct(n_total, 2 * m);  // P C^T
    VectorXd r(2 * m);             // C Y - b
    for (int k = 0; k < m; ++k) {
      const auto [a, b] = pairs[k];
      pct.middleCols<2>(2 * k) = p.middleCols<2>(a) - p.middleCols<2>(b);
      r.segment<2>(2 * k) = y.segment<2>(a) - y.segment<2>(b);
      summary.max_constraint_chi2 =
          std::max(summary.max_constraint_chi2, PairChi2(y, p, a, b, jitter));
    }
    MatrixXd s(2 * m, 2 * m);  // C P C^T
    for (int k = 0; k < m; ++k) {
      s.middleRows<2>(2 * k) =
          pct.middleRows<2>(pairs[k].first) - pct.middleRows<2>(pairs[k].second);
    }
    s = 0.5 * (s + s.transpose()).eval();
    s.diagonal().array() += jitter;
    Eigen::LLT<MatrixXd> llt(s);
    if (llt.info() != Eigen::Success) {
      throw std::invalid_argument(
          "SubmapFusion::Fuse: C P C^T is singular (duplicates already perfectly correlated); "
          "set FusionOptions::innovation_jitter_m2 > 0");
    }
    const VectorXd s_inv_r = llt.solve(r);
    summary.joint_constraint_chi2 = r.dot(s_inv_r);
    y -= pct * s_inv_r;
    // P+ = P - (P C^T) S^-1 (P C^T)^T = P - W W^T with W = P C^T L^-T: symmetric by construction.
    const MatrixXd w = llt.matrixL().solve(pct.transpose()).transpose();
    p.selfadjointView<Eigen::Lower>().rankUpdate(w, -1.0);
    p.triangularView<Eigen::StrictlyUpper>() = p.transpose();
  }

  // 6. New global state: the kept entries, fused poses as the new sub-map origins.
  VectorXd x_new(n_kept);
  MatrixXd p_new(n_kept, n_kept);
  for (int r = 0; r < n_kept; ++r) x_new(r) = y(kept[r]);
  for (int c = 0; c < n_kept; ++c) {
    for (int r = 0; r < n_kept; ++r) p_new(r, c) = p(kept[r], kept[c]);
  }
  for (size_t v = 0; v < vehicle_ids_.size(); ++v) x_new(3 * v + 2) = WrapAngle(x_new(3 * v + 2));
  for (size_t i = 0; i < maps.size(); ++i) {
    summary.position_trace_after_m2.push_back(PositionTrace(p, offset[i]));
    summary.vehicles.push_back(maps[i].vehicle_id);
  }
  summary.trace_reduction = diag_before.sum() - p_new.trace();
  if (options_.check_psd) {
    const double scale = std::max(1e-300, p_before_kept.diagonal().cwiseAbs().maxCoeff());
    const double tol = options_.psd_tolerance * std::max(1.0, scale);
    Eigen::SelfAdjointEigenSolver<MatrixXd> reduction(p_before_kept - p_new,
                                                      Eigen::EigenvaluesOnly);
    Eigen::SelfAdjointEigenSolver<MatrixXd> after(p_new, Eigen::EigenvaluesOnly);
    summary.psd_ok =
        reduction.eigenvalues().minCoeff() >= -tol && after.eigenvalues().minCoeff() >= -tol;
  }
  state_ = std::move(x_new);
  covariance_ = std::move(p_new);
  feature_ids_ = std::move(new_ids);
  summary.global_features = num_features();
  summary.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

}  // namespace cslam
