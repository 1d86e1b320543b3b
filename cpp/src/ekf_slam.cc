#include "cslam/ekf_slam.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <string>

#include "cslam/chi_square.h"
#include "jcbb.h"
#include "validation.h"

namespace cslam {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kTwoPi = 6.283185307179586;

// An observation covariance: finite and symmetric positive definite. `name()` builds the
// message's subject only for a bad one: this runs per observation.
template <class Name>
void RequireObservationCovariance(const Matrix2& R, const Name& name) {
  if (!R.allFinite()) throw std::invalid_argument(name() + " must be finite");
  if (!SymmetricPositiveDefinite2(R))
    throw std::invalid_argument(name() + " must be symmetric positive definite");
}

// One covariance per observation row; the message names the first bad row so that a caller
// can find the feature that produced it.
void RequireObservationCovariances(const std::vector<Matrix2>& R, Eigen::Index nobs,
                                   const char* where) {
  Require(static_cast<Eigen::Index>(R.size()) == nobs,
          std::string(where) + ": covariances must have one entry per observation (" +
              std::to_string(nobs) + "), got " + std::to_string(R.size()));
  for (size_t i = 0; i < R.size(); ++i) {
    RequireObservationCovariance(
        R[i], [&] { return std::string(where) + ": covariances[" + std::to_string(i) + "]"; });
  }
}

// A number for a message: 1e300 as "1e+300", not as its 301 digits.
std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

// Motion inputs within the physical bounds of validation.h (the caller checked finiteness).
void RequirePlausibleMotion(double u_mps, double v_mps, double r_radps, const char* where) {
  Require(std::abs(u_mps) <= kMaxSpeedMps && std::abs(v_mps) <= kMaxSpeedMps,
          std::string(where) + ": velocity must be within 1e3 m/s, got (" + Num(u_mps) + ", " +
              Num(v_mps) + ")");
  Require(std::abs(r_radps) <= kMaxYawRateRadps,
          std::string(where) + ": yaw rate must be within 1e3 rad/s, got " + Num(r_radps));
}

// An input's stamp plus the input delay must be a representable time.
void RequireInputTime(int64_t t_ns, int64_t delay_ns, const char* where) {
  Require(t_ns <= std::numeric_limits<int64_t>::max() - delay_ns,
          std::string(where) + ": t_ns + input_delay_ns overflows int64");
}

// The checks the per-event calls of Run make, made before Run changes anything. Non-finite
// values keep their meaning (a dropout, or a measurement counted as non-finite).
void RequirePlausibleEvent(const BatchEvents& ev, int64_t e, int64_t delay_ns) {
  const double* v = ev.values + e * kEventValueColumns;
  const std::string where = "EkfSlam::Run: event " + std::to_string(e);
  const auto finite = [&](int k) {
    for (int i = 0; i < k; ++i)
      if (!std::isfinite(v[i])) return false;
    return true;
  };
  switch (static_cast<EventKind>(ev.kind[e])) {
    case EventKind::kVelocity:
      if (v[2] == 0.0 && finite(2)) RequirePlausibleMotion(v[0], v[1], 0.0, where.c_str());
      RequireInputTime(ev.t_ns[e], delay_ns, where.c_str());
      break;
    case EventKind::kYawRate:
      if (v[1] == 0.0 && finite(1)) RequirePlausibleMotion(0.0, 0.0, v[0], where.c_str());
      RequireInputTime(ev.t_ns[e], delay_ns, where.c_str());
      break;
    case EventKind::kOdometry:
      if (v[2] == 0.0 && finite(2)) RequirePlausibleMotion(v[0], 0.0, v[1], where.c_str());
      RequireInputTime(ev.t_ns[e], delay_ns, where.c_str());
      break;
    case EventKind::kGps:
      Require(!(std::abs(v[0]) > kMaxPositionM) && !(std::abs(v[1]) > kMaxPositionM),
              where + ": GPS position must be within 1e8 m of the map origin");
      break;
    case EventKind::kRangeBearing:
      Require(!(std::abs(v[0]) > kMaxRangeM), where + ": range is beyond 1e6 m");
      break;
    default:
      break;
  }
}

// P(i, j) -= w0[i] w0[j] + w1[i] w1[j] for i >= j, over the lower triangle of a column-major
// matrix with leading dimension ld: the one pass over the triangle that a rank-2 EKF
// covariance update needs. Four columns per sweep, so each w0[i], w1[i] loaded serves four
// entries of P (measured on Zen 1: 2 columns 1.6x, 4 columns 1.2x, 8 columns 2.2x the time of
// a bare read+write pass, the last from too many concurrent streams). The arithmetic is
// written as explicit std::fma, which rounds identically on every machine; target_clones
// builds an FMA/AVX version picked at load time, and the baseline version gets the same
// results from libm's fma (slowly) on the rare x86-64 without FMA.
constexpr int kDowndateBlock = 4;

#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
__attribute__((target_clones("fma", "default")))
#endif
void LowerRank2Downdate(double* P, Eigen::Index ld, int n, const double* __restrict w0,
                        const double* __restrict w1) {
  constexpr int B = kDowndateBlock;
  int j = 0;
  for (; j + B <= n; j += B) {
    double* __restrict c[B];
    double a[B], b[B];
    for (int q = 0; q < B; ++q) {
      c[q] = P + (j + q) * ld;
      a[q] = w0[j + q];
      b[q] = w1[j + q];
    }
    // The lower part of the B x B diagonal block, then B full-height column segments.
    for (int q = 0; q < B; ++q)
      for (int i = j + q; i < j + B; ++i)
        c[q][i] = std::fma(-w1[i], b[q], std::fma(-w0[i], a[q], c[q][i]));
    for (int i = j + B; i < n; ++i) {
      const double p = w0[i];
      const double r = w1[i];
      for (int q = 0; q < B; ++q) c[q][i] = std::fma(-r, b[q], std::fma(-p, a[q], c[q][i]));
    }
  }
  for (; j < n; ++j) {
    double* c0 = P + j * ld;
    const double a0 = w0[j], b0 = w1[j];
    for (int i = j; i < n; ++i) c0[i] = std::fma(-w1[i], b0, std::fma(-w0[i], a0, c0[i]));
  }
}

}  // namespace

const char* ReasonName(UpdateReason reason) {
  switch (reason) {
    case UpdateReason::kAccepted:
      return "accepted";
    case UpdateReason::kInitialized:
      return "initialized";
    case UpdateReason::kGated:
      return "gated";
    case UpdateReason::kAmbiguous:
      return "ambiguous";
    case UpdateReason::kNonFinite:
      return "non_finite";
    case UpdateReason::kSingular:
      return "singular";
  }
  return "unknown";
}

void UpdateCounts::Add(UpdateReason reason) {
  switch (reason) {
    case UpdateReason::kAccepted:
      ++accepted;
      break;
    case UpdateReason::kInitialized:
      ++initialized;
      break;
    case UpdateReason::kGated:
      ++gated;
      break;
    case UpdateReason::kAmbiguous:
      ++ambiguous;
      break;
    case UpdateReason::kNonFinite:
      ++non_finite;
      break;
    case UpdateReason::kSingular:
      ++singular;
      break;
  }
}

void EkfSlamOptions::Validate() const {
  auto field = [](const char* name, const std::string& rule) {
    return std::string("EkfSlamOptions.") + name + " " + rule;
  };
  Require(NonNegative(velocity_u_noise_density), field("velocity_u_noise_density", "must be >= 0"));
  Require(NonNegative(velocity_v_noise_density), field("velocity_v_noise_density", "must be >= 0"));
  Require(NonNegative(yaw_rate_noise_density), field("yaw_rate_noise_density", "must be >= 0"));
  Require(NonNegative(dropout_velocity_noise_density),
          field("dropout_velocity_noise_density", "must be >= 0"));
  Require(NonNegative(dropout_yaw_rate_noise_density),
          field("dropout_yaw_rate_noise_density", "must be >= 0"));
  Require(Positive(input_timeout_s), field("input_timeout_s", "must be > 0"));
  Require(Positive(max_prediction_step_s), field("max_prediction_step_s", "must be > 0"));
  Require(input_delay_ns >= 0, field("input_delay_ns", "must be >= 0"));
  Require(Positive(range_sigma_m), field("range_sigma_m", "must be > 0"));
  Require(Positive(bearing_sigma_rad), field("bearing_sigma_rad", "must be > 0"));
  const int assoc = static_cast<int>(association);
  Require(assoc >= 0 && assoc <= 2, field("association", "must be known, nearest or jcbb"));
  Require(Probability(individual_gate_probability),
          field("individual_gate_probability", "must lie in (0, 1)"));
  Require(Probability(joint_gate_probability),
          field("joint_gate_probability", "must lie in (0, 1)"));
  Require(Probability(new_feature_gate_probability),
          field("new_feature_gate_probability", "must lie in (0, 1)"));
  Require(new_feature_gate_probability >= individual_gate_probability,
          field("new_feature_gate_probability", "must be >= individual_gate_probability"));
  Require(Probability(gps_heading_gate_probability),
          field("gps_heading_gate_probability", "must lie in (0, 1)"));
  Require(std::isfinite(gps_antenna_x_m), field("gps_antenna_x_m", "must be finite"));
  Require(std::isfinite(gps_antenna_y_m), field("gps_antenna_y_m", "must be finite"));
  Require(promote_after_observations >= 0, field("promote_after_observations", "must be >= 0"));
  Require(delete_after_misses >= 1, field("delete_after_misses", "must be >= 1"));
  Require(delete_confirmed_after_misses >= 0,
          field("delete_confirmed_after_misses", "must be >= 0 (0 = never)"));
  Require(NonNegative(min_range_m), field("min_range_m", "must be >= 0"));
  Require(max_range_m > min_range_m && !std::isnan(max_range_m),
          field("max_range_m", "must be > min_range_m"));
  Require(Positive(field_of_view_rad) && field_of_view_rad <= kTwoPi + 1e-12,
          field("field_of_view_rad", "must lie in (0, 2 pi]"));
  Require(jcbb_max_nodes >= 1, field("jcbb_max_nodes", "must be >= 1"));
  Require(Positive(odometry_scale_initial_sigma),
          field("odometry_scale_initial_sigma", "must be > 0"));
  Require(NonNegative(odometry_scale_random_walk),
          field("odometry_scale_random_walk", "must be >= 0"));
}

// --- construction and storage ---------------------------------------------------------------

EkfSlam::EkfSlam(const Options& options, const Pose2& pose, const Matrix3& pose_covariance,
                 int64_t time_ns)
    : options_(options), time_ns_(time_ns) {
  options_.Validate();
  Require(pose.allFinite(), "EkfSlam: pose must be finite");
  RequireCovariance(pose_covariance, "EkfSlam: pose_covariance", Definiteness::kSemidefinite);
  vehicle_dim_ = options_.estimate_odometry_scale ? 5 : 3;
  n_ = vehicle_dim_;
  Reserve(std::max(n_, 64));
  x_.head(n_).setZero();
  x_.head<3>() = pose;
  x_(2) = WrapAngle(pose.z());
  P_.topLeftCorner(n_, n_).setZero();
  P_.topLeftCorner<3, 3>() = pose_covariance;
  if (options_.estimate_odometry_scale) {
    x_(3) = 1.0;
    x_(4) = 1.0;
    const double v = options_.odometry_scale_initial_sigma * options_.odometry_scale_initial_sigma;
    P_(3, 3) = v;
    P_(4, 4) = v;
  }
  gate_individual_ = ChiSquareQuantile(options_.individual_gate_probability, 2);
  gate_new_feature_ = ChiSquareQuantile(options_.new_feature_gate_probability, 2);
  gate_gps_ = ChiSquareQuantile(options_.gps_heading_gate_probability, 2);
  gate_heading_ = ChiSquareQuantile(options_.gps_heading_gate_probability, 1);
}

void EkfSlam::Reserve(int n) {
  if (P_.rows() >= n) return;
  const int cap = std::max<int>(n, static_cast<int>(P_.rows() * 3 / 2) + 16);
  Eigen::MatrixXd P_new(cap, cap);
  Eigen::VectorXd x_new(cap);
  if (n_ > 0 && P_.rows() > 0) {
    for (int j = 0; j < n_; ++j) P_new.col(j).segment(j, n_ - j) = P_.col(j).segment(j, n_ - j);
    x_new.head(n_) = x_.head(n_);
  }
  P_.swap(P_new);
  x_.swap(x_new);
}

Matrix3 EkfSlam::pose_covariance() const {
  Matrix3 C;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) C(i, j) = P(i, j);
  return C;
}

Eigen::MatrixXd EkfSlam::covariance() const {
  Eigen::MatrixXd C(n_, n_);
  for (int j = 0; j < n_; ++j) {
    for (int i = j; i < n_; ++i) {
      C(i, j) = P_(i, j);
      C(j, i) = P_(i, j);
    }
  }
  return C;
}

std::vector<int64_t> EkfSlam::feature_ids() const {
  std::vector<int64_t> ids;
  ids.reserve(features_.size());
  for (const Feature& f : features_) ids.push_back(f.id);
  return ids;
}

std::vector<bool> EkfSlam::feature_confirmed() const {
  std::vector<bool> c;
  c.reserve(features_.size());
  for (const Feature& f : features_) c.push_back(f.confirmed);
  return c;
}

Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> EkfSlam::feature_positions() const {
  Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> out(num_features(), 2);
  for (int k = 0; k < num_features(); ++k) out.row(k) = x_.segment<2>(FeatureIndex(k)).transpose();
  return out;
}

std::vector<Matrix2> EkfSlam::feature_covariances() const {
  std::vector<Matrix2> out;
  out.reserve(features_.size());
  for (int k = 0; k < num_features(); ++k) {
    const int f = FeatureIndex(k);
    Matrix2 C;
    C << P(f, f), P(f + 1, f), P(f + 1, f), P(f + 1, f + 1);
    out.push_back(C);
  }
  return out;
}

Eigen::Vector2d EkfSlam::odometry_scale() const {
  if (!options_.estimate_odometry_scale) return Eigen::Vector2d(1.0, 1.0);
  return x_.segment<2>(3);
}

void EkfSlam::ResetSubmap() {
  const int old_n = n_;
  features_.clear();
  n_ = vehicle_dim_;
  (void)old_n;
  x_.head<3>().setZero();
  // Pose rows and columns are zeroed; the scale block (a vehicle property) is kept.
  for (int j = 0; j < 3; ++j) P_.col(j).segment(j, n_ - j).setZero();
}

void EkfSlam::SetState(const Eigen::VectorXd& state, const Eigen::MatrixXd& covariance,
                       const std::vector<int64_t>& ids, const std::vector<bool>& confirmed) {
  const int n = vehicle_dim_ + 2 * static_cast<int>(ids.size());
  Require(state.size() == n,
          "EkfSlam::SetState: state has " + std::to_string(state.size()) +
              " entries, expected vehicle_state_dim + 2 * len(ids) = " + std::to_string(n));
  Require(covariance.rows() == n && covariance.cols() == n,
          "EkfSlam::SetState: covariance must be " + std::to_string(n) + " x " + std::to_string(n));
  Require(confirmed.size() == ids.size(), "EkfSlam::SetState: confirmed must have one flag per id");
  Require(state.allFinite(), "EkfSlam::SetState: state must be finite");
  RequireCovariance(covariance, "EkfSlam::SetState: covariance", Definiteness::kSemidefinite);
  std::vector<int64_t> sorted = ids;
  std::sort(sorted.begin(), sorted.end());
  Require(std::adjacent_find(sorted.begin(), sorted.end()) == sorted.end(),
          "EkfSlam::SetState: ids must be unique");
  Require(sorted.empty() || sorted.front() >= 0, "EkfSlam::SetState: ids must be >= 0");
  features_.clear();
  n_ = 0;
  Reserve(n);
  n_ = n;
  x_.head(n) = state;
  x_(2) = WrapAngle(x_(2));
  for (int j = 0; j < n; ++j) P_.col(j).segment(j, n - j) = covariance.col(j).segment(j, n - j);
  next_feature_id_ =
      sorted.empty() ? next_feature_id_ : std::max(next_feature_id_, sorted.back() + 1);
  for (size_t k = 0; k < ids.size(); ++k) {
    Feature f;
    f.id = ids[k];
    f.confirmed = confirmed[k];
    features_.push_back(f);
  }
}

// --- prediction -----------------------------------------------------------------------------

// x_v <- f(x_v, u); P_vv <- F P_vv F^T + Q; P_mv <- P_mv F^T, with Q = G diag(s^2) G^T dt,
// G = d(rate)/d(input) = J_out_input / dt (the continuous-time noise Jacobian) and
// the scale states' random walk added on their diagonal.
void EkfSlam::PredictStep(double dt_s, const MotionInput& input_raw, double s_u2, double s_v2,
                          double s_r2) {
  MotionInput input = input_raw;
  if (options_.estimate_odometry_scale) {
    input.scale_uv = x_(3);
    input.scale_r = x_(4);
  }
  Matrix3 J_pose, J_input;
  Eigen::Matrix<double, 3, 2> J_scale;
  const Pose2 next = PredictPose(x_.head<3>(), input, dt_s, &J_pose, &J_input, &J_scale);
  x_.head<3>() = next;

  const int vd = vehicle_dim_;
  Eigen::Matrix<double, 5, 5> F = Eigen::Matrix<double, 5, 5>::Identity();
  F.topLeftCorner<3, 3>() = J_pose;
  if (vd == 5) F.block<3, 2>(0, 3) = J_scale;
  const Matrix3 G = J_input / dt_s;
  const Eigen::Vector3d sigma2(s_u2, s_v2, s_r2);
  Eigen::Matrix<double, 5, 5> Q = Eigen::Matrix<double, 5, 5>::Zero();
  Q.topLeftCorner<3, 3>() = G * sigma2.asDiagonal() * G.transpose() * dt_s;
  if (vd == 5) {
    const double rw = options_.odometry_scale_random_walk;
    Q(3, 3) = rw * rw * dt_s;
    Q(4, 4) = rw * rw * dt_s;
  }
  // Vehicle block.
  Eigen::Matrix<double, 5, 5> Pvv = Eigen::Matrix<double, 5, 5>::Zero();
  for (int i = 0; i < vd; ++i)
    for (int j = 0; j < vd; ++j) Pvv(i, j) = P(i, j);
  const Eigen::MatrixXd Fv = F.topLeftCorner(vd, vd);
  const Eigen::MatrixXd Pvv_new =
      Fv * Pvv.topLeftCorner(vd, vd) * Fv.transpose() + Q.topLeftCorner(vd, vd);
  for (int j = 0; j < vd; ++j)
    for (int i = j; i < vd; ++i) P_(i, j) = 0.5 * (Pvv_new(i, j) + Pvv_new(j, i));
  // Cross block: rows [vd, n) of columns [0, vd), contiguous per column.
  const int m = n_ - vd;
  if (m > 0) {
    if (vd == 3) {
      const Eigen::Matrix<double, Eigen::Dynamic, 3> B = P_.block(vd, 0, m, 3);
      P_.block(vd, 0, m, 3).noalias() = B * J_pose.transpose();
    } else {
      const Eigen::MatrixXd B = P_.block(vd, 0, m, vd);
      P_.block(vd, 0, m, vd).noalias() = B * Fv.transpose();
    }
  }
}

void EkfSlam::Predict(double dt_s, const Eigen::Vector2d& velocity_body_mps,
                      double yaw_rate_radps) {
  Require(Positive(dt_s) && dt_s <= 1e-9 * static_cast<double>(kMaxTimeSpanNs),
          "EkfSlam::Predict: dt_s must be in (0, 86400] s, got " + Num(dt_s));
  Require(velocity_body_mps.allFinite() && std::isfinite(yaw_rate_radps),
          "EkfSlam::Predict: inputs must be finite");
  RequirePlausibleMotion(velocity_body_mps.x(), velocity_body_mps.y(), yaw_rate_radps,
                         "EkfSlam::Predict");
  MotionInput in;
  in.u_mps = velocity_body_mps.x();
  in.v_mps = velocity_body_mps.y();
  in.r_radps = yaw_rate_radps;
  const double su = options_.velocity_u_noise_density;
  const double sv = options_.velocity_v_noise_density;
  const double sr = options_.yaw_rate_noise_density;
  PredictStep(dt_s, in, su * su, sv * sv, sr * sr);
  time_ns_ += static_cast<int64_t>(std::llround(dt_s * 1e9));
}

void EkfSlam::SetVelocity(int64_t t_ns, double u_mps, double v_mps, bool valid) {
  Require(!valid || (std::isfinite(u_mps) && std::isfinite(v_mps)),
          "EkfSlam::SetVelocity: a valid velocity must be finite");
  if (valid) RequirePlausibleMotion(u_mps, v_mps, 0.0, "EkfSlam::SetVelocity");
  RequireInputTime(t_ns, options_.input_delay_ns, "EkfSlam::SetVelocity");
  PendingInput p{t_ns + options_.input_delay_ns, true, u_mps, v_mps, valid};
  auto it = std::upper_bound(pending_.begin(), pending_.end(), p.effective_ns,
                             [](int64_t t, const PendingInput& q) { return t < q.effective_ns; });
  pending_.insert(it, p);
}

void EkfSlam::SetYawRate(int64_t t_ns, double r_radps, bool valid) {
  Require(!valid || std::isfinite(r_radps), "EkfSlam::SetYawRate: a valid yaw rate must be finite");
  if (valid) RequirePlausibleMotion(0.0, 0.0, r_radps, "EkfSlam::SetYawRate");
  RequireInputTime(t_ns, options_.input_delay_ns, "EkfSlam::SetYawRate");
  PendingInput p{t_ns + options_.input_delay_ns, false, r_radps, 0.0, valid};
  auto it = std::upper_bound(pending_.begin(), pending_.end(), p.effective_ns,
                             [](int64_t t, const PendingInput& q) { return t < q.effective_ns; });
  pending_.insert(it, p);
}

// Integrates held inputs from time_ns_ to t_ns in steps of at most max_prediction_step_s,
// also breaking where an input goes stale so the dropout noise starts on time.
void EkfSlam::Integrate(int64_t t_ns) {
  const int64_t max_step_ns =
      std::max<int64_t>(1, static_cast<int64_t>(options_.max_prediction_step_s * 1e9));
  const int64_t timeout_ns = static_cast<int64_t>(options_.input_timeout_s * 1e9);
  while (time_ns_ < t_ns) {
    int64_t end = std::min(t_ns, time_ns_ + max_step_ns);
    const bool vel_ok = velocity_in_.valid && time_ns_ - velocity_in_.stamp_ns < timeout_ns;
    const bool yaw_ok = yaw_rate_in_.valid && time_ns_ - yaw_rate_in_.stamp_ns < timeout_ns;
    if (vel_ok) end = std::min(end, velocity_in_.stamp_ns + timeout_ns);
    if (yaw_ok) end = std::min(end, yaw_rate_in_.stamp_ns + timeout_ns);
    const double dt = 1e-9 * static_cast<double>(end - time_ns_);
    MotionInput in;
    if (velocity_in_.ever_valid) {
      in.u_mps = velocity_in_.a;
      in.v_mps = velocity_in_.b;
    }
    if (yaw_rate_in_.ever_valid) in.r_radps = yaw_rate_in_.a;
    const double su =
        vel_ok ? options_.velocity_u_noise_density : options_.dropout_velocity_noise_density;
    const double sv =
        vel_ok ? options_.velocity_v_noise_density : options_.dropout_velocity_noise_density;
    const double sr =
        yaw_ok ? options_.yaw_rate_noise_density : options_.dropout_yaw_rate_noise_density;
    if (!vel_ok) health_.velocity_dropout_s += dt;
    if (!yaw_ok) health_.yaw_rate_dropout_s += dt;
    PredictStep(dt, in, su * su, sv * sv, sr * sr);
    time_ns_ = end;
  }
}

void EkfSlam::AdvanceTo(int64_t t_ns) {
  Require(WithinTimeSpan(time_ns_, t_ns), "EkfSlam::AdvanceTo: t_ns = " + std::to_string(t_ns) +
                                              " is more than a day after the filter's time " +
                                              std::to_string(time_ns_));
  if (t_ns < time_ns_) {
    ++health_.late_events;
    t_ns = time_ns_;
  }
  while (!pending_.empty() && pending_.front().effective_ns <= t_ns) {
    const PendingInput p = pending_.front();
    pending_.pop_front();
    if (p.effective_ns > time_ns_) Integrate(p.effective_ns);
    InputState& s = p.is_velocity ? velocity_in_ : yaw_rate_in_;
    // An invalid sample keeps the last valid value (held with dropout noise).
    s.valid = p.valid;
    s.stamp_ns = std::max(p.effective_ns, time_ns_);
    if (p.valid) {
      s.a = p.a;
      s.b = p.b;
      s.ever_valid = true;
    }
  }
  Integrate(t_ns);
}

// --- updates --------------------------------------------------------------------------------

template <int M, int K>
UpdateResult EkfSlam::SparseUpdate(const std::array<int, K>& cols,
                                   const Eigen::Matrix<double, M, K>& H,
                                   const Eigen::Matrix<double, M, 1>& nu,
                                   const Eigen::Matrix<double, M, M>& R, double gate,
                                   int angle_row) {
  (void)angle_row;
  UpdateResult res;
  // S = H P_ss H^T + R over the K touched columns.
  Eigen::Matrix<double, K, K> Pss;
  for (int a = 0; a < K; ++a)
    for (int b = 0; b < K; ++b) Pss(a, b) = P(cols[a], cols[b]);
  const Eigen::Matrix<double, M, M> S = H * Pss * H.transpose() + R;
  Eigen::LLT<Eigen::Matrix<double, M, M>> llt(S);
  if (llt.info() != Eigen::Success) {
    res.nis = kNaN;
    res.reason = UpdateReason::kSingular;
    return res;
  }
  const Eigen::Matrix<double, M, M> L = llt.matrixL();
  const Eigen::Matrix<double, M, 1> y = L.template triangularView<Eigen::Lower>().solve(nu);
  res.nis = y.squaredNorm();
  if (!(res.nis <= gate)) {
    res.reason = UpdateReason::kGated;
    return res;
  }
  // PHt = P(:, cols) H^T, gathering each touched column from the lower triangle: rows below
  // the diagonal from the column itself, rows above from the row (stride = capacity). It is
  // built in a reused buffer, column-major, then turned into W = PHt L^-T in place row by
  // row (M is 1 or 2), so that K nu = W y and K S K^T = W W^T.
  const int n = n_;
  if (work_.rows() < n || work_.cols() < M) work_.resize(P_.rows(), 2);
  double* w[M];
  for (int r = 0; r < M; ++r) w[r] = work_.data() + r * work_.rows();
  const double* base = P_.data();
  const Eigen::Index ld = P_.rows();
  double h[M][K];
  for (int r = 0; r < M; ++r)
    for (int q = 0; q < K; ++q) h[r][q] = H(r, q);
  // One sweep down the rows, in segments [lo, hi) between the (ascending) touched columns:
  // inside a segment the columns left of it are read down the column (i >= c) and the others
  // along row i of the stored triangle (stride ld), so each entry is read once and the two
  // adjacent feature columns share the cache line of their strided part.
  int lo = 0;
  for (int seg = 0; seg <= K; ++seg) {
    const int hi = seg < K ? cols[seg] : n;
    const double* src[K];
    Eigen::Index stride[K];
    for (int q = 0; q < K; ++q) {
      const bool down = q < seg;
      src[q] = down ? base + cols[q] * ld : base + cols[q];
      stride[q] = down ? 1 : ld;
    }
    for (int i = lo; i < hi; ++i) {
      double acc[M] = {};
      for (int q = 0; q < K; ++q) {
        const double p = src[q][i * stride[q]];
        for (int r = 0; r < M; ++r) acc[r] += h[r][q] * p;
      }
      for (int r = 0; r < M; ++r) w[r][i] = acc[r];
    }
    lo = std::max(lo, hi);
  }
  // Row i of W solves L w_i = p_i (forward substitution; M <= 2 written out).
  static_assert(M == 1 || M == 2, "SparseUpdate handles 1- and 2-row measurements");
  const double l00 = L(0, 0);
  if constexpr (M == 2) {
    const double l10 = L(1, 0), l11 = L(1, 1);
    const double y0 = y(0), y1 = y(1);
    double* __restrict w0 = w[0];
    double* __restrict w1 = w[1];
    double* __restrict xs = x_.data();
    for (int i = 0; i < n; ++i) {
      const double a = w0[i] / l00;
      const double b = (w1[i] - l10 * a) / l11;
      w0[i] = a;
      w1[i] = b;
      xs[i] += a * y0 + b * y1;
    }
  } else {
    const double y0 = y(0);
    double* __restrict w0 = w[0];
    double* __restrict xs = x_.data();
    for (int i = 0; i < n; ++i) {
      w0[i] /= l00;
      xs[i] += w0[i] * y0;
    }
  }
  x_(2) = WrapAngle(x_(2));
  // Symmetric rank-M downdate of the lower triangle: P -= W W^T.
  if constexpr (M == 2) {
    LowerRank2Downdate(P_.data(), ld, n, w[0], w[1]);
  } else {
    double* Pd = P_.data();
    for (int j = 0; j < n; ++j) {
      double* __restrict col = Pd + j * ld;
      const double a0 = w[0][j];
      for (int i = j; i < n; ++i) col[i] -= w[0][i] * a0;
    }
  }
  res.accepted = true;
  res.reason = UpdateReason::kAccepted;
  return res;
}

UpdateResult EkfSlam::UpdateGps(const Point2& position_enu_m, const Matrix2& covariance_m2) {
  Require(covariance_m2.allFinite() || !position_enu_m.allFinite(),
          "EkfSlam::UpdateGps: covariance must be finite");
  UpdateResult res;
  if (!position_enu_m.allFinite() || !covariance_m2.allFinite()) {
    res.nis = kNaN;
    res.reason = UpdateReason::kNonFinite;
    counts_.Add(res.reason);
    return res;
  }
  RequireCovariance(covariance_m2, "EkfSlam::UpdateGps: covariance_m2", Definiteness::kDefinite);
  Require(position_enu_m.cwiseAbs().maxCoeff() <= kMaxPositionM,
          "EkfSlam::UpdateGps: position_enu_m must be within 1e8 m of the map origin");
  Matrix23 J;
  const Point2 a(options_.gps_antenna_x_m, options_.gps_antenna_y_m);
  const Point2 g = GpsPosition(x_.head<3>(), a, &J);
  const Eigen::Vector2d nu = position_enu_m - g;
  res = SparseUpdate<2, 3>({0, 1, 2}, J, nu, covariance_m2, gate_gps_, -1);
  counts_.Add(res.reason);
  return res;
}

UpdateResult EkfSlam::UpdateHeading(double psi_rad, double variance_rad2) {
  UpdateResult res;
  if (!std::isfinite(psi_rad) || !std::isfinite(variance_rad2)) {
    res.nis = kNaN;
    res.reason = UpdateReason::kNonFinite;
    counts_.Add(res.reason);
    return res;
  }
  Require(variance_rad2 > 0.0, "EkfSlam::UpdateHeading: variance_rad2 must be > 0");
  Eigen::Matrix<double, 1, 1> H, nu, R;
  H << 1.0;
  nu << WrapAngle(psi_rad - x_(2));
  R << variance_rad2;
  res = SparseUpdate<1, 1>({2}, H, nu, R, gate_heading_, 0);
  counts_.Add(res.reason);
  return res;
}

UpdateResult EkfSlam::UpdateFeature(int k, const Eigen::Vector2d& z, const Matrix2& R) {
  const int f = FeatureIndex(k);
  Matrix23 J_pose;
  Matrix22 J_m;
  const Eigen::Vector2d zhat = RangeBearing(x_.head<3>(), x_.segment<2>(f), &J_pose, &J_m);
  Eigen::Vector2d nu = z - zhat;
  nu(1) = WrapAngle(nu(1));
  Eigen::Matrix<double, 2, 5> H;
  H.leftCols<3>() = J_pose;
  H.rightCols<2>() = J_m;
  UpdateResult res = SparseUpdate<2, 5>({0, 1, 2, f, f + 1}, H, nu, R, gate_individual_, 1);
  res.feature_id = features_[k].id;
  return res;
}

// m = g(x_v, z); P_mm = G_v P_vv G_v^T + G_z R G_z^T; P_m,all = G_v P_v,all.
UpdateResult EkfSlam::AddFeature(const Eigen::Vector2d& z, const Matrix2& R, int64_t id,
                                 bool confirmed) {
  Matrix23 G_v;
  Matrix22 G_z;
  const Point2 m = InverseRangeBearing(x_.head<3>(), z, &G_v, &G_z);
  const int n = n_;
  Reserve(n + 2);
  x_.segment<2>(n) = m;
  // New rows n, n+1 in columns [0, n): G_v times the pose rows of P.
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d p_vi(P(0, i), P(1, i), P(2, i));
    const Eigen::Vector2d row = G_v * p_vi;
    P_(n, i) = row(0);
    P_(n + 1, i) = row(1);
  }
  const Matrix3 Pvv = pose_covariance();
  const Matrix2 Pmm = G_v * Pvv * G_v.transpose() + G_z * R * G_z.transpose();
  P_(n, n) = Pmm(0, 0);
  P_(n + 1, n) = 0.5 * (Pmm(1, 0) + Pmm(0, 1));
  P_(n + 1, n + 1) = Pmm(1, 1);
  n_ = n + 2;
  Feature f;
  f.id = id;
  f.confirmed = confirmed;
  features_.push_back(f);
  next_feature_id_ = std::max(next_feature_id_, id + 1);
  UpdateResult res;
  res.accepted = true;
  res.nis = kNaN;
  res.reason = UpdateReason::kInitialized;
  res.feature_id = id;
  return res;
}

std::vector<EkfSlam::Candidate> EkfSlam::Candidates(const Eigen::Ref<const ObservationRows>& z,
                                                    const std::vector<Matrix2>& R, double gate,
                                                    std::vector<double>* min_d2) const {
  std::vector<Candidate> out;
  const int nobs = static_cast<int>(z.rows());
  const int nf = num_features();
  if (min_d2 != nullptr) min_d2->assign(nobs, std::numeric_limits<double>::infinity());
  const Matrix3 Pvv = pose_covariance();
  const Pose2 pose = x_.head<3>();
  for (int k = 0; k < nf; ++k) {
    const int f = FeatureIndex(k);
    Matrix23 H_v;
    Matrix22 H_m;
    const Eigen::Vector2d zhat = RangeBearing(pose, x_.segment<2>(f), &H_v, &H_m);
    Eigen::Matrix<double, 3, 2> Pvf;
    for (int a = 0; a < 3; ++a) {
      Pvf(a, 0) = P(a, f);
      Pvf(a, 1) = P(a, f + 1);
    }
    Matrix2 Pff;
    Pff << P(f, f), P(f + 1, f), P(f + 1, f), P(f + 1, f + 1);
    const Matrix2 HPH = H_v * Pvv * H_v.transpose() + H_v * Pvf * H_m.transpose() +
                        H_m * Pvf.transpose() * H_v.transpose() + H_m * Pff * H_m.transpose();
    for (int i = 0; i < nobs; ++i) {
      // S_i = H P H^T + R_i: the prediction part is shared, the noise is the row's own.
      Eigen::LLT<Matrix2> llt(Matrix2(HPH + R[i]));
      if (llt.info() != Eigen::Success) continue;
      Eigen::Vector2d nu = z.row(i).transpose() - zhat;
      nu(1) = WrapAngle(nu(1));
      const double d2 = nu.dot(llt.solve(nu));
      if (min_d2 != nullptr) (*min_d2)[i] = std::min((*min_d2)[i], d2);
      if (d2 < gate) {
        Candidate c;
        c.obs = i;
        c.feature = k;
        c.d2 = d2;
        c.nu = nu;
        c.H_v = H_v;
        c.H_m = H_m;
        out.push_back(c);
      }
    }
  }
  return out;
}

std::vector<int> EkfSlam::NearestNeighbour(int num_obs, std::vector<Candidate> cands) const {
  // Greedy over all compatible pairings by increasing distance, each feature used once: the
  // usual "unique nearest neighbour" (a plain per-observation argmin can match two
  // observations of one scan to one feature).
  std::sort(cands.begin(), cands.end(),
            [](const Candidate& a, const Candidate& b) { return a.d2 < b.d2; });
  std::vector<int> assign(num_obs, -1);
  std::vector<bool> used(num_features(), false);
  for (const Candidate& c : cands) {
    if (assign[c.obs] >= 0 || used[c.feature]) continue;
    assign[c.obs] = c.feature;
    used[c.feature] = true;
  }
  return assign;
}

// JCBB (jcbb.h) over the scan's observations, candidates best first. The joint innovation
// covariance is factored incrementally (one 2-row block of its Cholesky factor per pairing),
// so a search node costs O(p^2) for p pairings so far.
std::vector<int> EkfSlam::Jcbb(int num_obs, const std::vector<Candidate>& cands,
                               const std::vector<Matrix2>& R, bool* budget_hit) const {
  std::vector<std::vector<int>> by_obs(num_obs);
  for (int c = 0; c < static_cast<int>(cands.size()); ++c) by_obs[cands[c].obs].push_back(c);
  for (auto& list : by_obs)
    std::sort(list.begin(), list.end(), [&](int a, int b) { return cands[a].d2 < cands[b].d2; });
  std::vector<std::vector<int>> targets(num_obs);
  for (int i = 0; i < num_obs; ++i)
    for (int c : by_obs[i]) targets[i].push_back(cands[c].feature);

  class IncrementalFactor : public JointCompatibility {
   public:
    IncrementalFactor(const EkfSlam& filter, const std::vector<Candidate>& cands,
                      const std::vector<std::vector<int>>& by_obs, const std::vector<Matrix2>& R,
                      int num_obs)
        : f_(filter),
          cands_(cands),
          by_obs_(by_obs),
          R_(R),
          Pvv_(filter.pose_covariance()),
          L_(Eigen::MatrixXd::Zero(std::max(2 * num_obs, 1), std::max(2 * num_obs, 1))),
          y_(Eigen::VectorXd::Zero(std::max(2 * num_obs, 1))),
          nis_(1, 0.0) {}

    double Push(int level, int index) override {
      const int ci = by_obs_[level][index];
      const Candidate& c = cands_[ci];
      const int p = static_cast<int>(chosen_.size());
      const double nis_before = nis_.back();
      chosen_.push_back(ci);
      nis_.push_back(std::numeric_limits<double>::infinity());
      // Extend the factor: B = C(H, c), X = L^-1 B, Schur = C_cc - X^T X.
      const int d = 2 * p;
      Eigen::MatrixXd B(d, 2);
      for (int q = 0; q < p; ++q) B.block<2, 2>(2 * q, 0) = Cross(cands_[chosen_[q]], c);
      Eigen::MatrixXd X(d, 2);
      if (d > 0) X = L_.topLeftCorner(d, d).triangularView<Eigen::Lower>().solve(B);
      // Observation noise is independent across rows: only the diagonal block gets R_i.
      Matrix2 C_cc = Cross(c, c) + R_[c.obs];
      if (d > 0) C_cc -= X.transpose() * X;
      Eigen::LLT<Matrix2> llt(C_cc);
      if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
      const Matrix2 Lc = llt.matrixL();
      Eigen::Vector2d r = c.nu;
      if (d > 0) r -= X.transpose() * y_.head(d);
      const Eigen::Vector2d yc = Lc.triangularView<Eigen::Lower>().solve(r);
      // Rows d, d+1 are read only by deeper pushes, which follow only if this one passes.
      if (d > 0) L_.block(d, 0, 2, d) = X.transpose();
      L_.block<2, 2>(d, d) = Lc;
      y_.segment<2>(d) = yc;
      nis_.back() = nis_before + yc.squaredNorm();
      return nis_.back();
    }

    void Pop() override {
      chosen_.pop_back();
      nis_.pop_back();
    }

   private:
    // Cross-covariance block of two pairings: H_a P H_b^T over pose and the two features.
    Matrix2 Cross(const Candidate& a, const Candidate& b) const {
      const int fa = f_.FeatureIndex(a.feature);
      const int fb = f_.FeatureIndex(b.feature);
      Eigen::Matrix<double, 3, 2> Pv_fb, Pv_fa;
      Matrix2 Pfa_fb;
      for (int r = 0; r < 3; ++r) {
        Pv_fb(r, 0) = f_.P(r, fb);
        Pv_fb(r, 1) = f_.P(r, fb + 1);
        Pv_fa(r, 0) = f_.P(r, fa);
        Pv_fa(r, 1) = f_.P(r, fa + 1);
      }
      Pfa_fb << f_.P(fa, fb), f_.P(fa, fb + 1), f_.P(fa + 1, fb), f_.P(fa + 1, fb + 1);
      return Matrix2(a.H_v * Pvv_ * b.H_v.transpose() + a.H_v * Pv_fb * b.H_m.transpose() +
                     a.H_m * Pv_fa.transpose() * b.H_v.transpose() +
                     a.H_m * Pfa_fb * b.H_m.transpose());
    }

    const EkfSlam& f_;
    const std::vector<Candidate>& cands_;
    const std::vector<std::vector<int>>& by_obs_;
    const std::vector<Matrix2>& R_;
    const Matrix3 Pvv_;
    Eigen::MatrixXd L_;        // Cholesky factor of the joint innovation covariance
    Eigen::VectorXd y_;        // L^-1 times the stacked innovations
    std::vector<int> chosen_;  // candidate indices of the hypothesis, in depth order
    std::vector<double> nis_;  // joint NIS per depth (nis_[0] = 0: no pairing)
  };

  IncrementalFactor joint(*this, cands, by_obs, R, num_obs);
  JcbbOptions options;
  options.joint_probability = options_.joint_gate_probability;
  options.max_nodes = options_.jcbb_max_nodes;
  const JcbbResult result = JcbbSearch(targets, num_features(), &joint, options);
  if (budget_hit != nullptr) *budget_hit = result.budget_hit;
  return result.assignment;
}

std::vector<int> EkfSlam::Associate(const Eigen::Ref<const ObservationRows>& z,
                                    const std::vector<Matrix2>& covariances,
                                    Association mode) const {
  Require(mode != Association::kKnown, "EkfSlam::Associate: mode must be nearest or jcbb");
  RequireObservationCovariances(covariances, z.rows(), "EkfSlam::Associate");
  const int nobs = static_cast<int>(z.rows());
  const std::vector<Candidate> cands = Candidates(z, covariances, gate_individual_, nullptr);
  if (mode == Association::kNearestNeighbour) return NearestNeighbour(nobs, cands);
  return Jcbb(nobs, cands, covariances, nullptr);
}

std::vector<int> EkfSlam::Associate(const Eigen::Ref<const ObservationRows>& z,
                                    const Matrix2& covariance, Association mode) const {
  RequireObservationCovariance(covariance,
                               [] { return std::string("EkfSlam::Associate: covariance"); });
  return Associate(z, std::vector<Matrix2>(z.rows(), covariance), mode);
}

void EkfSlam::RemoveFeatures(const std::vector<bool>& remove) {
  std::vector<int> keep_idx;  // state indices kept
  for (int i = 0; i < vehicle_dim_; ++i) keep_idx.push_back(i);
  std::vector<Feature> kept;
  for (int k = 0; k < num_features(); ++k) {
    if (remove[k]) continue;
    kept.push_back(features_[k]);
    keep_idx.push_back(FeatureIndex(k));
    keep_idx.push_back(FeatureIndex(k) + 1);
  }
  const int n = static_cast<int>(keep_idx.size());
  // In-place compaction is safe: keep_idx is increasing, so each target precedes its source.
  for (int jn = 0; jn < n; ++jn) {
    const int jo = keep_idx[jn];
    for (int in = jn; in < n; ++in) P_(in, jn) = P_(keep_idx[in], jo);
    x_(jn) = x_(jo);
  }
  n_ = n;
  features_.swap(kept);
}

void EkfSlam::CountMissesAndPrune(const std::vector<bool>& seen) {
  const Pose2 pose = x_.head<3>();
  std::vector<bool> remove(num_features(), false);
  bool any = false;
  const double half_fov = 0.5 * options_.field_of_view_rad;
  for (int k = 0; k < num_features(); ++k) {
    Feature& f = features_[k];
    if (seen[k]) continue;
    const Eigen::Vector2d zhat = RangeBearing(pose, x_.segment<2>(FeatureIndex(k)));
    const bool visible = zhat(0) >= options_.min_range_m && zhat(0) <= options_.max_range_m &&
                         std::abs(zhat(1)) <= half_fov;
    if (!visible) continue;
    ++f.misses;
    const bool drop = f.confirmed ? (options_.delete_confirmed_after_misses > 0 &&
                                     f.misses >= options_.delete_confirmed_after_misses)
                                  : f.misses >= options_.delete_after_misses;
    if (drop) {
      remove[k] = true;
      any = true;
      ++health_.deleted_features;
    }
  }
  if (any) RemoveFeatures(remove);
}

std::vector<UpdateResult> EkfSlam::UpdateRangeBearing(const Eigen::Ref<const ObservationRows>& z,
                                                      const std::vector<int64_t>* ids,
                                                      const Matrix2& covariance) {
  RequireObservationCovariance(
      covariance, [] { return std::string("EkfSlam::UpdateRangeBearing: covariance"); });
  return UpdateRangeBearing(z, ids, std::vector<Matrix2>(z.rows(), covariance));
}

std::vector<UpdateResult> EkfSlam::UpdateRangeBearing(const Eigen::Ref<const ObservationRows>& z,
                                                      const std::vector<int64_t>* ids,
                                                      const std::vector<Matrix2>& covariances) {
  const int nobs = static_cast<int>(z.rows());
  RequireObservationCovariances(covariances, z.rows(), "EkfSlam::UpdateRangeBearing");
  std::vector<UpdateResult> results(nobs);
  std::vector<bool> finite(nobs);
  for (int i = 0; i < nobs; ++i) {
    Require(!(std::abs(z(i, 0)) > kMaxRangeM), "EkfSlam::UpdateRangeBearing: range of row " +
                                                   std::to_string(i) + " (" + Num(z(i, 0)) +
                                                   " m) is beyond 1e6 m");
    finite[i] = z.row(i).allFinite() && z(i, 0) > 0.0;
    if (!finite[i]) {
      results[i].nis = kNaN;
      results[i].reason = UpdateReason::kNonFinite;
    }
  }

  if (ids != nullptr) {
    Require(static_cast<int>(ids->size()) == nobs,
            "EkfSlam::UpdateRangeBearing: ids must have one entry per observation (" +
                std::to_string(nobs) + "), got " + std::to_string(ids->size()));
    for (int64_t id : *ids) Require(id >= 0, "EkfSlam::UpdateRangeBearing: ids must be >= 0");
    for (int i = 0; i < nobs; ++i) {
      if (!finite[i]) continue;
      const int64_t id = (*ids)[i];
      int k = -1;
      for (int q = 0; q < num_features(); ++q) {
        if (features_[q].id == id) {
          k = q;
          break;
        }
      }
      // Known labels are trusted: a labelled feature is confirmed when first seen.
      results[i] = k < 0 ? AddFeature(z.row(i).transpose(), covariances[i], id, true)
                         : UpdateFeature(k, z.row(i).transpose(), covariances[i]);
      if (k >= 0 && results[i].accepted) ++features_[k].hits;
    }
    for (const UpdateResult& r : results) counts_.Add(r.reason);
    return results;
  }

  Require(options_.association != Association::kKnown,
          "EkfSlam::UpdateRangeBearing: association is 'known' but no ids were given");
  // Association on the finite observations only.
  std::vector<int> obs_rows;
  for (int i = 0; i < nobs; ++i)
    if (finite[i]) obs_rows.push_back(i);
  ObservationRows zf(obs_rows.size(), 2);
  std::vector<Matrix2> Rf(obs_rows.size());
  for (size_t q = 0; q < obs_rows.size(); ++q) {
    zf.row(q) = z.row(obs_rows[q]);
    Rf[q] = covariances[obs_rows[q]];
  }
  std::vector<double> min_d2;
  const std::vector<Candidate> cands = Candidates(zf, Rf, gate_individual_, &min_d2);
  std::vector<int> assign;
  if (options_.association == Association::kJcbb) {
    bool budget_hit = false;
    assign = Jcbb(static_cast<int>(zf.rows()), cands, Rf, &budget_hit);
    if (budget_hit) ++health_.jcbb_budget_hits;
  } else {
    assign = NearestNeighbour(static_cast<int>(zf.rows()), cands);
  }

  // Updates of associated features first (sequential, each re-gated on the current state),
  // then new features, so that they are initialized from the corrected pose.
  for (size_t q = 0; q < assign.size(); ++q) {
    if (assign[q] < 0) continue;
    const int i = obs_rows[q];
    const int k = assign[q];  // indices stay valid: no feature is removed until the end
    results[i] = UpdateFeature(k, zf.row(q).transpose(), Rf[q]);
    if (results[i].accepted) {
      Feature& f = features_[k];
      ++f.hits;
      f.misses = 0;
      if (!f.confirmed && f.hits >= options_.promote_after_observations) {
        f.confirmed = true;
        ++health_.promoted_features;
      }
    }
  }
  const int nf_before = num_features();
  for (size_t q = 0; q < assign.size(); ++q) {
    if (assign[q] >= 0) continue;
    const int i = obs_rows[q];
    if (min_d2[q] > gate_new_feature_) {
      results[i] = AddFeature(zf.row(q).transpose(), Rf[q], next_feature_id_,
                              options_.promote_after_observations == 0);
    } else {
      results[i].nis = min_d2[q];
      results[i].reason = UpdateReason::kAmbiguous;
    }
  }
  // Miss counting over the features that existed before this scan.
  std::vector<bool> seen(num_features(), false);
  for (int k = nf_before; k < num_features(); ++k) seen[k] = true;
  for (size_t q = 0; q < assign.size(); ++q)
    if (assign[q] >= 0) seen[assign[q]] = true;
  CountMissesAndPrune(seen);
  for (const UpdateResult& r : results) counts_.Add(r.reason);
  return results;
}

namespace {

#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
__attribute__((target_clones("fma", "default")))
#endif
double
ReadLowerTriangle(const double* base, Eigen::Index ld, int n) {
  // Eight independent accumulators: without them the adds form one dependency chain and the
  // kernel measures add latency instead of memory bandwidth (no -ffast-math reassociation).
  double acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  for (int j = 0; j < n; ++j) {
    const double* col = base + j * ld;
    int i = j;
    for (; i + 8 <= n; i += 8)
      for (int q = 0; q < 8; ++q) acc[q] += col[i + q];
    for (; i < n; ++i) acc[0] += col[i];
  }
  return ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]));
}

#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
__attribute__((target_clones("fma", "default")))
#endif
void ReadWriteLowerTriangle(double* base, Eigen::Index ld, int n, double one, double zero) {
  for (int j = 0; j < n; ++j) {
    double* __restrict col = base + j * ld;
    for (int i = j; i < n; ++i) col[i] = std::fma(col[i], one, zero);
  }
}

}  // namespace

double EkfSlam::StreamReadPass() const { return ReadLowerTriangle(P_.data(), P_.rows(), n_); }

void EkfSlam::StreamReadWritePass(double one, double zero) {
  ReadWriteLowerTriangle(P_.data(), P_.rows(), n_, one, zero);
}

// --- batch ----------------------------------------------------------------------------------

BatchOutput EkfSlam::Run(const BatchEvents& ev) {
  Require(ev.n >= 0, "EkfSlam::Run: n must be >= 0");
  Require(ev.n == 0 || (ev.t_ns != nullptr && ev.kind != nullptr && ev.values != nullptr),
          "EkfSlam::Run: t_ns, kind and values are required");
  for (int64_t e = 0; e < ev.n; ++e) {
    Require(ev.kind[e] >= 0 && ev.kind[e] < kNumEventKinds,
            "EkfSlam::Run: kind[" + std::to_string(e) + "] = " + std::to_string(ev.kind[e]) +
                " is not an EventKind");
    Require(e == 0 || ev.t_ns[e] >= ev.t_ns[e - 1],
            "EkfSlam::Run: t_ns must be non-decreasing (event " + std::to_string(e) + ")");
    // Checked before the first event is applied: a bad event leaves the filter untouched.
    Require(WithinTimeSpan(e == 0 ? time_ns_ : ev.t_ns[e - 1], ev.t_ns[e]),
            "EkfSlam::Run: event " + std::to_string(e) +
                " is more than a day after the one before it (or the filter's time)");
    RequirePlausibleEvent(ev, e, options_.input_delay_ns);
  }
  BatchOutput out;
  const size_t n = static_cast<size_t>(ev.n);
  out.nis.assign(n, kNaN);
  out.outcome.assign(n, -1);
  out.result_feature_id.assign(n, -1);
  const Matrix2 R_default = Eigen::Vector2d(options_.range_sigma_m * options_.range_sigma_m,
                                            options_.bearing_sigma_rad * options_.bearing_sigma_rad)
                                .asDiagonal();
  auto record = [&](int64_t e) {
    if (((ev.record_kinds_mask >> ev.kind[e]) & 1u) == 0) return;
    out.t_ns.push_back(ev.t_ns[e]);
    out.event_index.push_back(e);
    for (int i = 0; i < 3; ++i) out.poses.push_back(x_(i));
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) out.pose_covariances.push_back(P(i, j));
  };
  auto store = [&](int64_t e, const UpdateResult& r) {
    out.nis[e] = r.nis;
    out.outcome[e] = static_cast<int8_t>(r.reason);
    out.result_feature_id[e] = r.feature_id;
    out.counts[ev.kind[e]].Add(r.reason);
  };

  int64_t e = 0;
  while (e < ev.n) {
    const double* v = ev.values + e * kEventValueColumns;
    const EventKind kind = static_cast<EventKind>(ev.kind[e]);
    AdvanceTo(ev.t_ns[e]);
    switch (kind) {
      case EventKind::kVelocity:
        SetVelocity(ev.t_ns[e], v[0], v[1],
                    v[2] == 0.0 && std::isfinite(v[0]) && std::isfinite(v[1]));
        break;
      case EventKind::kYawRate:
        SetYawRate(ev.t_ns[e], v[0], v[1] == 0.0 && std::isfinite(v[0]));
        break;
      case EventKind::kOdometry: {
        const bool ok = v[2] == 0.0 && std::isfinite(v[0]) && std::isfinite(v[1]);
        SetVelocity(ev.t_ns[e], v[0], 0.0, ok);
        SetYawRate(ev.t_ns[e], v[1], ok);
        break;
      }
      case EventKind::kGps: {
        Matrix2 C;
        C << v[2], v[4], v[4], v[3];
        store(e, UpdateGps(Point2(v[0], v[1]), C));
        break;
      }
      case EventKind::kHeading:
        store(e, UpdateHeading(v[0], v[1]));
        break;
      case EventKind::kRangeBearing: {
        // One scan: consecutive range-bearing events at the same time with the same kind of
        // association (known / unknown), each with its own variances. Splitting a scan where
        // the variances change would associate its parts separately and count every feature
        // seen in the other part as missed.
        const bool known = ev.feature_id != nullptr && ev.feature_id[e] >= 0;
        int64_t end = e + 1;
        auto same = [&](int64_t q) {
          const bool q_known = ev.feature_id != nullptr && ev.feature_id[q] >= 0;
          return ev.kind[q] == ev.kind[e] && ev.t_ns[q] == ev.t_ns[e] && q_known == known;
        };
        while (end < ev.n && same(end)) ++end;
        ObservationRows z(end - e, 2);
        std::vector<Matrix2> R(end - e, R_default);
        std::vector<int64_t> ids;
        for (int64_t q = e; q < end; ++q) {
          const double* w = ev.values + q * kEventValueColumns;
          z(q - e, 0) = w[0];
          z(q - e, 1) = w[1];
          if (w[2] > 0.0) R[q - e](0, 0) = w[2];
          if (w[3] > 0.0) R[q - e](1, 1) = w[3];
          if (known) ids.push_back(ev.feature_id[q]);
        }
        const std::vector<UpdateResult> res = UpdateRangeBearing(z, known ? &ids : nullptr, R);
        for (int64_t q = e; q < end; ++q) {
          store(q, res[q - e]);
          record(q);
        }
        e = end;
        continue;
      }
      case EventKind::kSample:
        break;
    }
    record(e);
    ++e;
  }
  return out;
}

}  // namespace cslam
