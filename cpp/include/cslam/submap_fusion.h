// Constrained Local Sub-map Filter (CLSF) fusion of N vehicles' local EKF-SLAM sub-maps
// (Williams, Dissanayake, Durrant-Whyte, ICRA 2002; docs/algorithms.md, "CLSF fusion").
//
// The global state X_G = [o_1, ..., o_N, m_1, ..., m_K] holds, in frame G, the origin o_i of
// each vehicle's current sub-map frame L_i and the global point features, with full covariance
// P_G. Local filters are plain EKF-SLAM in L_i and never see X_G: fusion takes their maps as
// data (LocalMap), so this class does not depend on any filter implementation.
//
// Fusion of a subset S of vehicles:
//   1. aggregate [X_G; X_L_i, i in S] with block-diagonal covariance;
//   2. transform each local pose and feature q into G as o_i (+) q (Jacobians of composition);
//   3. associate duplicates (known IDs, or a Mahalanobis gate with JCBB where candidates compete);
//   4. impose m_a - m_b = 0 for each pair: K = P C^T (C P C^T)^-1, X+ = X - K C X, P+ = P - K C P;
//   5. drop one state of each pair, append the other local features as global features, and
//      replace o_i by vehicle i's fused global pose: the caller restarts its local filter at
//      pose 0 with zero covariance and no features (a new sub-map opened at the fused pose).
//
// Structure used for cost: J P J^T is never formed densely. The transformed covariance is
// assembled block by block: the global block is unchanged, local-to-global blocks are
// J_o P_G(o_i, :), and local blocks are J_o P_G(o_i, o_j) J_o^T + J_q P_L J_q^T.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "cslam/se2.h"

namespace cslam {

// One vehicle's local sub-map handed to fusion: state [x_v (3), m_1 (2), ..., m_n (2)] in L_i.
struct LocalMap {
  int vehicle_id = 0;
  Pose2 pose = Pose2::Zero();             // vehicle pose x_v^{L_i}
  std::vector<std::int64_t> feature_ids;  // dataset label per feature; negative = unlabelled
  Eigen::Matrix2Xd features_m;            // feature positions in L_i, one column each
  Eigen::MatrixXd covariance;             // (3 + 2n) square, pose first, features in order

  // Throws std::invalid_argument on inconsistent sizes, non-finite values or asymmetry.
  void validate() const;
  int num_features() const { return static_cast<int>(features_m.cols()); }
};

// Transforms a local state [x_v; m_1..m_n] into G through origin o: out = [o (+) x_v; o (+) m_k].
// J_out_origin is (3+2n) x 3, J_out_local is (3+2n) x (3+2n) block diagonal.
Eigen::VectorXd TransformLocalState(const Pose2& origin, const Eigen::VectorXd& local_state,
                                    Eigen::MatrixXd* J_out_origin = nullptr,
                                    Eigen::MatrixXd* J_out_local = nullptr);

// When to fuse. A zero field disables that trigger; on-demand fusion is a direct call to Fuse.
struct FusionPolicy {
  std::int64_t every_ns = 0;      // fuse when this much time has passed since the last fusion
  double every_distance_m = 0.0;  // fuse when a vehicle travelled this far in its sub-map
  int every_features = 0;         // fuse when a local sub-map holds this many features

  void validate() const;
  // True when any enabled trigger fires for a vehicle with this sub-map state.
  bool Due(std::int64_t now_ns, std::int64_t last_fusion_ns, double distance_in_submap_m,
           int local_features) const;
};

struct FusionOptions {
  enum class Association {
    kKnownIds,  // features with a label (id >= 0) match by label; unlabelled ones are gated
    kGated,     // ignore labels: Mahalanobis gate, JCBB among competing candidates
  };
  Association association = Association::kKnownIds;
  // Chi-square threshold (2 dof) on d^T S^-1 d for a feature pair to be individually
  // compatible; 13.82 is the 99.9 % quantile so true duplicates are rarely missed.
  double gate_chi2 = 13.82;
  // Probability for the joint-compatibility test of JCBB (chi-square with 2 * pairs dof).
  double jcbb_joint_probability = 0.999;
  // Node budget for one JCBB search; beyond it the best hypothesis found so far is used.
  int jcbb_max_nodes = 20000;
  // Under kKnownIds, a labelled pair whose Mahalanobis distance exceeds this is refused: the
  // local feature is dropped (marginalized out), neither fused nor added, and counted in
  // FusionSummary::known_id_rejected. It protects the map from a local feature initialized
  // from an outlier (an initialization is never gated by the local filter); <= 0 trusts
  // labels unconditionally.
  double known_id_reject_chi2 = 0.0;
  // known_id_reject_chi2 applies only to labels >= this: callers put one-shot features
  // (robot-to-robot sightings) in a label range of their own and leave landmarks trusted.
  std::int64_t known_id_reject_min_label = 0;
  // Added to the diagonal of C P C^T before inversion (m^2); 0 for the exact update. A tiny
  // value keeps the solve defined when two duplicates are already perfectly correlated.
  double innovation_jitter_m2 = 0.0;
  // Run an eigen-decomposition check that P+ is positive semi-definite (O(n^3): for tests
  // and debugging, off in production). A failure sets FusionSummary::psd_ok = false.
  bool check_psd = false;
  // Tolerance of that check, relative to the largest diagonal entry.
  double psd_tolerance = 1e-9;

  void validate() const;
};

struct FusionSummary {
  std::vector<int> vehicles;           // vehicles fused, in the order given
  int duplicates_found = 0;            // constraint pairs imposed
  int features_added = 0;              // local features appended as new global features
  int known_id_rejected = 0;           // labelled pairs refused by known_id_reject_chi2
  int jcbb_nodes = 0;                  // JCBB nodes explored (0 when no candidates competed)
  int global_features = 0;             // features in the global map after fusion
  double max_constraint_chi2 = 0.0;    // largest Mahalanobis distance of an imposed pair
  double joint_constraint_chi2 = 0.0;  // (C X)^T (C P C^T)^-1 (C X) over all pairs
  // Per fused vehicle (same order as vehicles): trace of its 2x2 global position covariance
  // just before (after transformation) and after the constraint update.
  std::vector<double> position_trace_before_m2;
  std::vector<double> position_trace_after_m2;
  // Sum of traces of the covariance of all states kept (poses and features) before minus
  // after: the covariance reduction the constraints bought.
  double trace_reduction = 0.0;
  bool psd_ok = true;  // only checked when FusionOptions::check_psd
  double elapsed_s = 0.0;
};

// A vehicle's pose in G with its covariance: o_i (+) x_v^{L_i}.
struct GlobalPose {
  Pose2 pose = Pose2::Zero();
  Matrix3 covariance = Matrix3::Zero();
};

class SubmapFusion {
 public:
  explicit SubmapFusion(const FusionOptions& options = FusionOptions());

  // Registers a vehicle whose first sub-map origin in G is `origin` with covariance
  // `origin_covariance` (uncorrelated with the rest of X_G: a GPS fix or a surveyed start).
  // Throws if the id is already registered or the covariance is not symmetric PSD-shaped.
  void AddVehicle(int vehicle_id, const Pose2& origin, const Matrix3& origin_covariance);

  // Fuses the given vehicles' local maps (any non-empty subset, each vehicle at most once).
  // On return each fused vehicle's origin is its fused global pose: reset its local filter.
  FusionSummary Fuse(const std::vector<LocalMap>& local_maps);

  // Marginalizes out the global features with these labels (drops their rows and columns,
  // exact for a Gaussian); returns how many were removed. Unknown labels are ignored.
  int MarginalizeFeatures(const std::vector<std::int64_t>& labels);

  // o_i (+) x_v with covariance J_o P_oo J_o^T + J_x P_xx J_x^T (local filter independent).
  GlobalPose VehicleGlobalPose(const LocalMap& local_map) const;

  const Eigen::VectorXd& state() const { return state_; }
  const Eigen::MatrixXd& covariance() const { return covariance_; }
  const std::vector<std::int64_t>& feature_ids() const { return feature_ids_; }
  const std::vector<int>& vehicle_ids() const { return vehicle_ids_; }
  int num_features() const { return static_cast<int>(feature_ids_.size()); }
  // Offset of vehicle `vehicle_id`'s origin in state(); throws for an unknown id.
  int OriginIndex(int vehicle_id) const;
  // Offset of global feature k (0-based) in state().
  int FeatureIndex(int k) const { return 3 * static_cast<int>(vehicle_ids_.size()) + 2 * k; }
  Eigen::Matrix2Xd FeaturePositions() const;
  const FusionOptions& options() const { return options_; }

 private:
  FusionOptions options_;
  std::vector<int> vehicle_ids_;
  std::vector<std::int64_t> feature_ids_;
  Eigen::VectorXd state_;
  Eigen::MatrixXd covariance_;
};

}  // namespace cslam
