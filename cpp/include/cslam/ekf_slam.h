// EKF-SLAM for one surface craft (docs/algorithms.md, from "The boat motion model" to
// "Feature management"; the sub-map frame in "The boat's sub-map frame").
//
// State x = [x_m, y_m, psi_rad, (s_uv, s_r), m_1x, m_1y, ..., m_Kx, m_Ky]: the vehicle pose in
// the (sub-)map frame, optionally two odometry scale factors (Options::estimate_odometry_scale),
// then point features. `vehicle_state_dim()` is 3 or 5; feature k sits at
// `vehicle_state_dim() + 2 k`. Feature order can change when features are deleted: use
// `feature_ids()` to name them.
//
// Cost: the covariance is kept as its lower triangle only (column-major, with spare capacity
// so that adding a feature does not reallocate). A range-bearing update touches the 5
// columns its Jacobian has (pose + one feature) to form P H^T, then applies the symmetric
// rank-2 downdate P -= W W^T (W = P H^T L^-T, S = L L^T) over the lower triangle: one pass
// over n(n+1)/2 entries, no O(n^3) work. Prediction is O(n) (the pose rows only).
//
// Outcomes are data: every update returns an UpdateResult; a gated measurement is a normal
// result. Misuse (wrong sizes, non-positive variances, bad options) throws
// std::invalid_argument.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <deque>
#include <string>
#include <vector>

#include "cslam/range_bearing.h"
#include "cslam/se2.h"

namespace cslam {

// How observations of a range-bearing scan are matched to map features.
enum class Association {
  kKnown = 0,             // the caller supplies a feature id per observation
  kNearestNeighbour = 1,  // individually compatible, closest by Mahalanobis distance, unique
  kJcbb = 2,              // joint compatibility branch and bound (Neira & Tardos 2001)
};

// Why an update ended the way it did. Names (ReasonName) are the Python `reason` strings.
enum class UpdateReason : int8_t {
  kAccepted = 0,     // applied to the state
  kInitialized = 1,  // a new feature was added from this observation (state augmented)
  kGated = 2,        // NIS above the chi-square gate: not applied (an outlier or a misassociation)
  kAmbiguous = 3,    // unknown association: compatible with no feature but too close to one to
                     // start a new feature safely
  kNonFinite = 4,    // the measurement or its covariance had a NaN/inf: not applied
  kSingular = 5,     // innovation covariance not positive definite: not applied
};
const char* ReasonName(UpdateReason reason);

struct UpdateResult {
  bool accepted = false;  // the state changed (applied update or new feature)
  double nis = 0.0;       // normalized innovation squared nu^T S^-1 nu (NaN when not formed)
  UpdateReason reason = UpdateReason::kAccepted;
  int64_t feature_id = -1;  // the feature updated or created; -1 for GPS/heading or none
};

struct EkfSlamOptions {
  // White-noise density of the surge velocity input u, m/s/sqrt(Hz): position random walk.
  double velocity_u_noise_density = 0.05;
  // White-noise density of the sway velocity input v, m/s/sqrt(Hz).
  double velocity_v_noise_density = 0.05;
  // White-noise density of the yaw-rate input r, rad/s/sqrt(Hz): heading random walk.
  double yaw_rate_noise_density = 0.005;
  // Velocity noise density used while the velocity input is stale or invalid (DVL dropout).
  double dropout_velocity_noise_density = 0.5;
  // Yaw-rate noise density used while the yaw-rate input is stale or invalid.
  double dropout_yaw_rate_noise_density = 0.05;
  // An input older than this (seconds since its stamp) counts as a dropout.
  double input_timeout_s = 1.0;
  // AdvanceTo integrates in steps no longer than this, so that turning is followed closely.
  double max_prediction_step_s = 0.1;
  // Inputs take effect this many nanoseconds after their stamp (a known transport or command
  // lead; MRCLAM's commanded odometry leads the motion by 0.16-0.3 s). 0 = at their stamp.
  int64_t input_delay_ns = 0;
  // Standard deviation of a range measurement, m, when the caller gives no covariance.
  double range_sigma_m = 0.1;
  // Standard deviation of a bearing measurement, rad, when the caller gives no covariance.
  double bearing_sigma_rad = 0.01;
  // How range-bearing observations are associated when the caller passes no ids.
  Association association = Association::kNearestNeighbour;
  // Chi-square probability (2 dof) of the individual-compatibility gate on a range-bearing
  // innovation; also the NIS gate of known-id range-bearing updates.
  double individual_gate_probability = 0.99;
  // Chi-square probability (2 dof per pairing) of JCBB's joint-compatibility gate.
  double joint_gate_probability = 0.99;
  // An unassociated observation starts a new feature only if its squared Mahalanobis
  // distance to every feature exceeds the chi-square(2) quantile of this probability;
  // between the two gates it is reported as ambiguous.
  double new_feature_gate_probability = 0.9999;
  // Chi-square probability of the NIS gate on GPS (2 dof) and heading (1 dof) updates.
  double gps_heading_gate_probability = 0.999;
  // Body-frame position of the GPS antenna relative to the vehicle origin, m (x fwd, y port).
  double gps_antenna_x_m = 0.0;
  double gps_antenna_y_m = 0.0;
  // A tentative feature (unknown association) is confirmed after this many re-observations.
  int promote_after_observations = 2;
  // A tentative feature is deleted after this many consecutive scans in which it was
  // predicted visible but not observed.
  int delete_after_misses = 3;
  // Same for confirmed features; 0 keeps confirmed features for ever.
  int delete_confirmed_after_misses = 0;
  // "Predicted visible": range within [min_range_m, max_range_m] and |bearing| within half
  // the field of view. Used for miss counting only.
  double min_range_m = 0.0;
  double max_range_m = 1.0e9;
  double field_of_view_rad = 6.283185307179586;
  // JCBB stops after this many search nodes and keeps the best hypothesis found.
  int jcbb_max_nodes = 200000;
  // Augment the state with scale factors on (u, v) and on r (initial value 1); off by default.
  bool estimate_odometry_scale = false;
  // Initial standard deviation of the odometry scale factors.
  double odometry_scale_initial_sigma = 0.1;
  // Random-walk density of the scale factors, 1/sqrt(s): lets them drift slowly.
  double odometry_scale_random_walk = 1.0e-4;

  // Throws std::invalid_argument naming the first field that is out of range.
  void Validate() const;
};

// Counts of update outcomes since construction (or the last ResetCounts).
struct UpdateCounts {
  int64_t accepted = 0;
  int64_t initialized = 0;
  int64_t gated = 0;
  int64_t ambiguous = 0;
  int64_t non_finite = 0;
  int64_t singular = 0;
  void Add(UpdateReason reason);
};

// Input health over the filter's life: seconds integrated with a stale/invalid input.
struct InputHealth {
  double velocity_dropout_s = 0.0;
  double yaw_rate_dropout_s = 0.0;
  int64_t late_events = 0;        // AdvanceTo called with a time before the filter's time
  int64_t jcbb_budget_hits = 0;   // scans where JCBB stopped at jcbb_max_nodes
  int64_t deleted_features = 0;   // features removed by miss counting
  int64_t promoted_features = 0;  // tentative features confirmed
};

// Batch event kinds for EkfSlam::Run; `values` columns per kind are documented there.
enum class EventKind : int32_t {
  kVelocity = 0,
  kYawRate = 1,
  kOdometry = 2,
  kGps = 3,
  kHeading = 4,
  kRangeBearing = 5,
  kSample = 6,
};
constexpr int kEventValueColumns = 5;
constexpr int kNumEventKinds = 7;

// A time-ordered list of events; arrays of length n (values is n x 5, row-major).
struct BatchEvents {
  const int64_t* t_ns = nullptr;
  const int32_t* kind = nullptr;
  const double* values = nullptr;
  const int64_t* feature_id = nullptr;  // may be null: unknown association for every scan
  int64_t n = 0;
  uint32_t record_kinds_mask = 0xFFFFFFFFu;  // bit k set: record a pose row after kind k
};

struct BatchOutput {
  std::vector<int64_t> t_ns;               // per recorded row
  std::vector<int64_t> event_index;        // per recorded row: index of the event
  std::vector<double> poses;               // per recorded row: x, y, psi
  std::vector<double> pose_covariances;    // per recorded row: 3x3 row-major
  std::vector<double> nis;                 // per event: NIS (NaN when not an update)
  std::vector<int8_t> outcome;             // per event: UpdateReason, -1 when not an update
  std::vector<int64_t> result_feature_id;  // per event: feature updated/created, else -1
  std::array<UpdateCounts, kNumEventKinds> counts{};  // per event kind
};

class EkfSlam {
 public:
  using Options = EkfSlamOptions;
  using ObservationRows = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

  // Starts at `pose` with covariance `pose_covariance` (symmetric PSD), no features, time
  // `time_ns`. Throws std::invalid_argument for invalid options or covariance.
  EkfSlam(const Options& options, const Pose2& pose, const Matrix3& pose_covariance,
          int64_t time_ns = 0);

  // --- prediction -------------------------------------------------------------------------

  // One prediction step of dt_s (> 0) with the given inputs and the nominal noise densities;
  // advances time_ns by dt_s. Pending multi-rate inputs are not consulted.
  void Predict(double dt_s, const Eigen::Vector2d& velocity_body_mps, double yaw_rate_radps);

  // Multi-rate inputs: each value holds from its stamp (+ input_delay_ns) until the next.
  // `valid = false` marks a dropout (e.g. DVL without bottom lock): the last valid value is
  // held with the dropout noise density.
  void SetVelocity(int64_t t_ns, double u_mps, double v_mps, bool valid = true);
  void SetYawRate(int64_t t_ns, double r_radps, bool valid = true);
  // Integrates the latest inputs from time_ns() to t_ns. A t_ns before time_ns() does
  // nothing (counted in health().late_events): the filter does not rewind.
  void AdvanceTo(int64_t t_ns);

  // --- updates ----------------------------------------------------------------------------

  // GPS antenna position (E, N) in the map frame with its 2x2 covariance, m^2.
  UpdateResult UpdateGps(const Point2& position_enu_m, const Matrix2& covariance_m2);
  // Absolute heading psi (rad, counter-clockwise from east) with its variance, rad^2.
  UpdateResult UpdateHeading(double psi_rad, double variance_rad2);
  // One scan of range-bearing observations (rows: range_m, bearing_rad), each with its own
  // 2x2 covariance (covariances[i] for row i; symmetric positive definite, else
  // std::invalid_argument naming the row). Individual gating, nearest neighbour, JCBB's joint
  // innovation covariance (R_i on its block diagonal), the updates and new features all use
  // the row's own covariance. `ids` (one per row, >= 0) selects known association; nullptr
  // uses options().association (which must then not be kKnown). Returns one result per row.
  std::vector<UpdateResult> UpdateRangeBearing(const Eigen::Ref<const ObservationRows>& z,
                                               const std::vector<int64_t>* ids,
                                               const std::vector<Matrix2>& covariances);
  // The same with one covariance shared by every row (identical results to passing it once
  // per row).
  std::vector<UpdateResult> UpdateRangeBearing(const Eigen::Ref<const ObservationRows>& z,
                                               const std::vector<int64_t>* ids,
                                               const Matrix2& covariance);

  // Data association alone (the state is not changed): for each observation the index of
  // the matched feature (position in feature_ids()), or -1. `mode` must not be kKnown.
  // One covariance per observation, validated as in UpdateRangeBearing.
  std::vector<int> Associate(const Eigen::Ref<const ObservationRows>& z,
                             const std::vector<Matrix2>& covariances, Association mode) const;
  // The same with one covariance shared by every observation.
  std::vector<int> Associate(const Eigen::Ref<const ObservationRows>& z, const Matrix2& covariance,
                             Association mode) const;

  // --- batch ------------------------------------------------------------------------------

  // Processes a whole event list (see BatchEvents): before each event the filter advances to
  // its time. values columns by kind:
  //   kVelocity:      u_mps, v_mps, invalid (nonzero = dropout)
  //   kYawRate:       r_radps, invalid (nonzero = dropout)
  //   kOdometry:      v_mps, omega_radps (unicycle: u = v, lateral 0, r = omega), invalid
  //   kGps:           E_m, N_m, var_E_m2, var_N_m2, cov_EN_m2
  //   kHeading:       psi_rad, var_rad2
  //   kRangeBearing:  range_m, bearing_rad, var_range_m2, var_bearing_rad2 (<= 0: options)
  //   kSample:        nothing (only records a row)
  // Consecutive kRangeBearing events with equal t_ns and the same kind of association
  // (known / unknown) form one scan (associated jointly), each event with its own variances.
  // feature_id[i] >= 0 gives known association for a range-bearing event, -1 unknown.
  BatchOutput Run(const BatchEvents& events);

  // --- state access -----------------------------------------------------------------------

  const Options& options() const { return options_; }
  int64_t time_ns() const { return time_ns_; }
  int vehicle_state_dim() const { return vehicle_dim_; }
  int num_features() const { return static_cast<int>(features_.size()); }
  int state_dim() const { return n_; }
  Pose2 pose() const { return x_.head<3>(); }
  Matrix3 pose_covariance() const;
  Eigen::VectorXd state() const { return x_.head(n_); }
  Eigen::MatrixXd covariance() const;  // full symmetric n x n
  std::vector<int64_t> feature_ids() const;
  std::vector<bool> feature_confirmed() const;
  Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> feature_positions() const;
  std::vector<Matrix2> feature_covariances() const;
  // Odometry scale factors (s_uv, s_r); (1, 1) when not estimated.
  Eigen::Vector2d odometry_scale() const;
  const UpdateCounts& counts() const { return counts_; }
  const InputHealth& health() const { return health_; }

  // Memory-bandwidth reference kernels for the bench: one pass over the stored lower
  // triangle of the covariance (the exact memory the rank-2 update streams through).
  // StreamReadPass only reads (returns the sum so the loads cannot be elided);
  // StreamReadWritePass rewrites every entry as P = P * one + zero with run-time scalars,
  // which the compiler cannot fold, so it has the update's load+store traffic.
  double StreamReadPass() const;
  void StreamReadWritePass(double one, double zero);

  // --- sub-map control (CLSF) -------------------------------------------------------------

  // Opens a new sub-map: pose 0 with zero covariance, no features. Time, inputs and the
  // odometry scale estimates (value and variance, a property of the vehicle) are kept.
  void ResetSubmap();
  // Replaces the whole state: `state` (n), `covariance` (n x n, symmetric), one id and
  // confirmed flag per feature, n = vehicle_state_dim() + 2 * ids.size().
  void SetState(const Eigen::VectorXd& state, const Eigen::MatrixXd& covariance,
                const std::vector<int64_t>& ids, const std::vector<bool>& confirmed);

 private:
  struct Feature {
    int64_t id = -1;
    bool confirmed = false;
    int hits = 0;    // re-observations since creation
    int misses = 0;  // consecutive predicted-visible scans without an observation
  };
  struct Candidate {  // one individually compatible (observation, feature) pairing
    int obs = -1;
    int feature = -1;
    double d2 = 0.0;
    Eigen::Vector2d nu;
    Matrix23 H_v;  // d z / d pose
    Matrix22 H_m;  // d z / d feature
  };

  // Lower-triangle access: P(i, j) for any i, j.
  double P(int i, int j) const { return i >= j ? P_(i, j) : P_(j, i); }
  int FeatureIndex(int k) const { return vehicle_dim_ + 2 * k; }
  void Reserve(int n);
  void PredictStep(double dt_s, const MotionInput& input, double s_uv2, double s_v2, double s_r2);
  void Integrate(int64_t t_ns);
  // The sparse EKF update over K state columns; gate is a NIS threshold.
  template <int M, int K>
  UpdateResult SparseUpdate(const std::array<int, K>& cols, const Eigen::Matrix<double, M, K>& H,
                            const Eigen::Matrix<double, M, 1>& nu,
                            const Eigen::Matrix<double, M, M>& R, double gate, int angle_row);
  UpdateResult UpdateFeature(int k, const Eigen::Vector2d& z, const Matrix2& R);
  UpdateResult AddFeature(const Eigen::Vector2d& z, const Matrix2& R, int64_t id, bool confirmed);
  // R[i] is the covariance of observation row i (in these functions' row numbering).
  std::vector<Candidate> Candidates(const Eigen::Ref<const ObservationRows>& z,
                                    const std::vector<Matrix2>& R, double gate,
                                    std::vector<double>* min_d2) const;
  std::vector<int> NearestNeighbour(int num_obs, std::vector<Candidate> cands) const;
  std::vector<int> Jcbb(int num_obs, const std::vector<Candidate>& cands,
                        const std::vector<Matrix2>& R, bool* budget_hit) const;
  void CountMissesAndPrune(const std::vector<bool>& seen);
  void RemoveFeatures(const std::vector<bool>& remove);

  Options options_;
  int vehicle_dim_ = 3;
  int n_ = 3;
  Eigen::VectorXd x_;     // capacity-sized; the first n_ entries are the state
  Eigen::MatrixXd P_;     // capacity-sized; lower triangle of the first n_ x n_ block is P
  Eigen::MatrixXd work_;  // capacity x 2 scratch for P H^T / W in the sparse update
  std::vector<Feature> features_;
  int64_t next_feature_id_ = 0;
  int64_t time_ns_ = 0;

  struct InputState {
    double a = 0.0, b = 0.0;  // (u, v) or (r, unused)
    bool ever_valid = false;
    bool valid = false;
    int64_t stamp_ns = 0;
  };
  struct PendingInput {
    int64_t effective_ns;
    bool is_velocity;
    double a, b;
    bool valid;
  };
  InputState velocity_in_;
  InputState yaw_rate_in_;
  std::deque<PendingInput> pending_;

  double gate_individual_ = 0.0;
  double gate_new_feature_ = 0.0;
  double gate_gps_ = 0.0;
  double gate_heading_ = 0.0;
  UpdateCounts counts_;
  InputHealth health_;
};

}  // namespace cslam
