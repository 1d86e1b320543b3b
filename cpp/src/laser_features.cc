#include "cslam/laser_features.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include "validation.h"

namespace cslam {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Covariance of p = r (cos b, sin b) from independent range and bearing noise.
Matrix2 XyCovarianceFromRangeBearing(double r, double b, const Matrix2& covariance_rb) {
  Matrix2 J;
  J << std::cos(b), -r * std::sin(b), std::sin(b), r * std::cos(b);
  return J * covariance_rb * J.transpose();
}

struct ScanPoint {
  Point2 p;
  Matrix2 covariance;
  double range;
  double angle;
  int beam;
};

// Distance of p from the infinite line through a and b (a != b), or |p - a| when a == b.
double DistanceToChord(const Point2& a, const Point2& b, const Point2& p) {
  const Point2 ab = b - a;
  const double len = ab.norm();
  if (len < 1e-12) return (p - a).norm();
  return std::abs(ab.x() * (p.y() - a.y()) - ab.y() * (p.x() - a.x())) / len;
}

LaserLine FitRun(const std::vector<ScanPoint>& cluster, int first, int last) {
  std::vector<Point2> pts;
  std::vector<Matrix2> covs;
  pts.reserve(last - first + 1);
  covs.reserve(last - first + 1);
  for (int i = first; i <= last; ++i) {
    pts.push_back(cluster[i].p);
    covs.push_back(cluster[i].covariance);
  }
  LaserLine line = FitLineTotalLeastSquares(pts, covs);
  line.first_beam = cluster[first].beam;
  line.last_beam = cluster[last].beam;
  return line;
}

double MaxResidual(const std::vector<ScanPoint>& cluster, int first, int last,
                   const LaserLine& line) {
  const Point2 n(std::cos(line.alpha_rad), std::sin(line.alpha_rad));
  double worst = 0.0;
  for (int i = first; i <= last; ++i) {
    worst = std::max(worst, std::abs(n.dot(cluster[i].p) - line.d_m));
  }
  return worst;
}

// Split-and-merge over one cluster: returns runs as (first, last) indices into the cluster.
std::vector<std::pair<int, int>> SplitAndMerge(const std::vector<ScanPoint>& cluster,
                                               const LaserFeatureOptions& options) {
  std::vector<std::pair<int, int>> runs;
  // Split (iterative end-point fit), depth-first so that runs come out in beam order.
  std::vector<std::pair<int, int>> stack = {{0, static_cast<int>(cluster.size()) - 1}};
  while (!stack.empty()) {
    const auto [first, last] = stack.back();
    stack.pop_back();
    int worst_index = -1;
    double worst = 0.0;
    for (int i = first + 1; i < last; ++i) {
      const double dist = DistanceToChord(cluster[first].p, cluster[last].p, cluster[i].p);
      if (dist > worst) {
        worst = dist;
        worst_index = i;
      }
    }
    if (worst_index < 0 || worst <= options.line_split_distance_m) {
      runs.emplace_back(first, last);
      continue;
    }
    // The farthest return is the likely corner: it ends the first run, and the second run
    // starts after it, so that no return supports two lines (their fits stay independent).
    stack.emplace_back(worst_index + 1, last);
    stack.emplace_back(first, worst_index);
  }
  // Merge neighbours whose joint fit stays within the split distance (the split step can
  // over-segment a noisy straight wall).
  bool merged = true;
  while (merged && runs.size() > 1) {
    merged = false;
    for (size_t k = 0; k + 1 < runs.size(); ++k) {
      const int first = runs[k].first;
      const int last = runs[k + 1].second;
      if (last - first + 1 < 3) continue;
      const LaserLine joint = FitRun(cluster, first, last);
      if (MaxResidual(cluster, first, last, joint) <= options.line_split_distance_m) {
        runs[k].second = last;
        runs.erase(runs.begin() + static_cast<std::ptrdiff_t>(k) + 1);
        merged = true;
        break;
      }
    }
  }
  // Boundary refinement: the split point is the return farthest from a chord, which may
  // belong to either side of a corner (it depends on the scan direction). Move each
  // boundary return to the neighbouring run whose line fits it better until none moves.
  for (size_t k = 0; k + 1 < runs.size(); ++k) {
    for (int iteration = 0; iteration < 8; ++iteration) {
      auto& a = runs[k];
      auto& b = runs[k + 1];
      if (a.second - a.first + 1 < 3 || b.second - b.first + 1 < 3) break;
      const LaserLine line_a = FitRun(cluster, a.first, a.second - 1);
      const LaserLine line_b = FitRun(cluster, b.first + 1, b.second);
      const auto residual = [&](const LaserLine& line, int i) {
        return std::abs(std::cos(line.alpha_rad) * cluster[i].p.x() +
                        std::sin(line.alpha_rad) * cluster[i].p.y() - line.d_m);
      };
      if (residual(line_b, a.second) < residual(line_a, a.second)) {
        --a.second;
        --b.first;
      } else if (residual(line_a, b.first) < residual(line_b, b.first)) {
        ++a.second;
        ++b.first;
      } else {
        break;
      }
    }
  }
  return runs;
}

Point2 ProjectOntoLine(const LaserLine& line, const Point2& p) {
  const Point2 n(std::cos(line.alpha_rad), std::sin(line.alpha_rad));
  return p - (n.dot(p) - line.d_m) * n;
}

// True when every return of ``cluster`` is within ``tolerance_m`` of the chord between its
// end returns and the chord is longer than four times that (see flat_point_tolerance_m).
bool IsFlatPiece(const std::vector<ScanPoint>& cluster, double extent_m, double tolerance_m) {
  if (tolerance_m <= 0.0 || cluster.size() < 3 || extent_m <= 4.0 * tolerance_m) return false;
  const Point2& a = cluster.front().p;
  const Point2& b = cluster.back().p;
  for (const ScanPoint& sp : cluster) {
    if (DistanceToChord(a, b, sp.p) > tolerance_m) return false;
  }
  return true;
}

LaserFeature MakePointFeature(const std::vector<ScanPoint>& cluster, double beam_step_rad,
                              const LaserFeatureOptions& options) {
  const int n = static_cast<int>(cluster.size());
  double range_sum = 0.0;
  for (const ScanPoint& sp : cluster) range_sum += sp.range;
  const double range_mean = range_sum / n;
  const double first_angle = cluster.front().angle;
  const double last_angle = cluster.back().angle;
  // The silhouette reaches on average half a beam beyond each extreme return.
  const double width_rad = std::abs(last_angle - first_angle) + beam_step_rad;
  const double bearing = WrapAngle(first_angle + 0.5 * WrapAngle(last_angle - first_angle));

  LaserFeature f;
  f.kind = LaserFeatureKind::kPoint;
  f.first_beam = cluster.front().beam;
  f.last_beam = cluster.back().beam;
  // Each silhouette edge is uncertain by a uniform beam step: var = step^2 / 12 per edge.
  const double edge_var = beam_step_rad * beam_step_rad / 12.0;
  double var_range = options.range_sigma_m * options.range_sigma_m / n;
  const double var_bearing =
      options.bearing_sigma_rad * options.bearing_sigma_rad / n + 2.0 * edge_var / 4.0;
  double range = range_mean;
  if (options.circle_correction) {
    // Circle of radius R, centre at D = range_mean + (pi/4) R, silhouette half-angle phi with
    // R = D sin(phi)  =>  R = range_mean sin(phi) / (1 - (pi/4) sin(phi)).
    const double s = std::sin(std::min(0.5 * width_rad, 0.5 * kPi - 1e-3));
    const double radius = range_mean * s / (1.0 - 0.25 * kPi * s);
    const double correction = 0.25 * kPi * radius;
    // dR/dwidth ~ D / 2 (small angles); the width has the two edges' variance.
    const double var_radius = 0.25 * range_mean * range_mean * 2.0 * edge_var;
    const double model_sigma = options.point_shape_sigma_fraction * correction;
    var_range += 0.0625 * kPi * kPi * var_radius + model_sigma * model_sigma;
    range += correction;
    f.radius_m = radius;
  }
  f.range_m = range;
  f.bearing_rad = bearing;
  f.position_m = Point2(range * std::cos(bearing), range * std::sin(bearing));
  f.covariance_range_bearing << var_range, 0.0, 0.0, var_bearing;
  f.covariance_xy = XyCovarianceFromRangeBearing(range, bearing, f.covariance_range_bearing);
  return f;
}

}  // namespace

void LaserFeatureOptions::Validate() const {
  Require(NonNegative(min_range_m), "LaserFeatureOptions: min_range_m must be >= 0");
  Require(std::isfinite(max_range_m) && max_range_m > min_range_m,
          "LaserFeatureOptions: max_range_m must be finite and > min_range_m");
  Require(Positive(range_sigma_m), "LaserFeatureOptions: range_sigma_m must be > 0");
  Require(Positive(bearing_sigma_rad), "LaserFeatureOptions: bearing_sigma_rad must be > 0");
  Require(breakpoint_incidence_rad > 0.0 && breakpoint_incidence_rad < 0.5 * kPi,
          "LaserFeatureOptions: breakpoint_incidence_rad must be in (0, pi/2)");
  Require(max_missing_beams >= 0, "LaserFeatureOptions: max_missing_beams must be >= 0");
  Require(min_cluster_points >= 1, "LaserFeatureOptions: min_cluster_points must be >= 1");
  Require(NonNegative(max_point_extent_m), "LaserFeatureOptions: max_point_extent_m must be >= 0");
  Require(NonNegative(flat_point_tolerance_m),
          "LaserFeatureOptions: flat_point_tolerance_m must be >= 0");
  Require(NonNegative(point_shape_sigma_fraction),
          "LaserFeatureOptions: point_shape_sigma_fraction must be >= 0");
  Require(Positive(line_split_distance_m),
          "LaserFeatureOptions: line_split_distance_m must be > 0");
  Require(min_line_points >= 2, "LaserFeatureOptions: min_line_points must be >= 2");
  Require(NonNegative(min_line_length_m), "LaserFeatureOptions: min_line_length_m must be >= 0");
  Require(min_corner_angle_rad > 0.0 && min_corner_angle_rad <= 0.5 * kPi,
          "LaserFeatureOptions: min_corner_angle_rad must be in (0, pi/2]");
  Require(NonNegative(max_corner_gap_m), "LaserFeatureOptions: max_corner_gap_m must be >= 0");
}

LaserLine FitLineTotalLeastSquares(const std::vector<Point2>& points,
                                   const std::vector<Matrix2>& point_covariances) {
  if (points.size() < 2) {
    throw std::invalid_argument("FitLineTotalLeastSquares: need at least 2 points");
  }
  if (points.size() != point_covariances.size()) {
    throw std::invalid_argument("FitLineTotalLeastSquares: points and covariances differ in size");
  }
  const double n = static_cast<double>(points.size());
  Point2 centroid = Point2::Zero();
  for (const Point2& p : points) centroid += p;
  centroid /= n;
  Matrix2 scatter = Matrix2::Zero();
  for (const Point2& p : points) scatter += (p - centroid) * (p - centroid).transpose();
  // The normal is the direction of least spread: eigenvalues come sorted ascending.
  Eigen::SelfAdjointEigenSolver<Matrix2> eig(scatter);
  Point2 normal = eig.eigenvectors().col(0);
  double d = normal.dot(centroid);
  if (d < 0.0) {
    normal = -normal;
    d = -d;
  }
  LaserLine line;
  line.alpha_rad = std::atan2(normal.y(), normal.x());
  line.d_m = d;

  // First-order covariance: residual r_i = n(alpha).p_i - d, with dr/dalpha = t.p_i
  // (t = (-sin alpha, cos alpha)) and dr/dd = -1; each r_i has variance n^T C_i n.
  // Cov(alpha, d) = (sum_i w_i J_i^T J_i)^-1 (Gauss-Newton at the optimum).
  const Point2 tangent(-normal.y(), normal.x());
  Matrix2 information = Matrix2::Zero();
  double sum_sq = 0.0;
  for (size_t i = 0; i < points.size(); ++i) {
    const double var = normal.dot(point_covariances[i] * normal);
    if (!(var > 0.0)) {
      throw std::invalid_argument("FitLineTotalLeastSquares: point covariance not positive");
    }
    Eigen::RowVector2d J(tangent.dot(points[i]), -1.0);
    information += J.transpose() * J / var;
    const double r = normal.dot(points[i]) - d;
    sum_sq += r * r;
  }
  line.covariance_alpha_d = information.inverse();
  line.rms_residual_m = std::sqrt(sum_sq / n);
  line.start_m = ProjectOntoLine(line, points.front());
  line.end_m = ProjectOntoLine(line, points.back());
  return line;
}

bool IntersectLines(const LaserLine& a, const LaserLine& b, Point2* point_m,
                    Matrix2* covariance_xy) {
  Matrix2 A;
  A << std::cos(a.alpha_rad), std::sin(a.alpha_rad), std::cos(b.alpha_rad), std::sin(b.alpha_rad);
  const double det = A.determinant();  // = sin(alpha_b - alpha_a)
  if (std::abs(det) < 1e-6) return false;
  const Matrix2 A_inv = A.inverse();
  const Point2 p = A_inv * Eigen::Vector2d(a.d_m, b.d_m);
  // A p = d  =>  dp = A^-1 (dd - dA p); row k of dA/dalpha_k is t_k^T.
  const Point2 t_a(-std::sin(a.alpha_rad), std::cos(a.alpha_rad));
  const Point2 t_b(-std::sin(b.alpha_rad), std::cos(b.alpha_rad));
  Eigen::Matrix<double, 2, 4> J;  // with respect to (alpha_a, d_a, alpha_b, d_b)
  J.col(0) = -A_inv.col(0) * t_a.dot(p);
  J.col(1) = A_inv.col(0);
  J.col(2) = -A_inv.col(1) * t_b.dot(p);
  J.col(3) = A_inv.col(1);
  Eigen::Matrix4d C = Eigen::Matrix4d::Zero();
  C.topLeftCorner<2, 2>() = a.covariance_alpha_d;
  C.bottomRightCorner<2, 2>() = b.covariance_alpha_d;
  if (point_m != nullptr) *point_m = p;
  if (covariance_xy != nullptr) *covariance_xy = J * C * J.transpose();
  return true;
}

Matrix2 RangeBearingCovarianceFromXy(const Point2& point_m, const Matrix2& covariance_xy) {
  const double r2 = point_m.squaredNorm();
  if (!(r2 > 0.0)) {
    throw std::invalid_argument("RangeBearingCovarianceFromXy: point at the sensor origin");
  }
  const double r = std::sqrt(r2);
  Matrix2 J;
  J << point_m.x() / r, point_m.y() / r, -point_m.y() / r2, point_m.x() / r2;
  return J * covariance_xy * J.transpose();
}

RangeBearingObservations FeaturesAsRangeBearing(const std::vector<LaserFeature>& features,
                                                const Pose2& sensor_in_body) {
  RangeBearingObservations out;
  out.z.resize(static_cast<Eigen::Index>(features.size()), 2);
  out.covariance.reserve(features.size());
  out.feature_index.reserve(features.size());
  const Matrix2 R = Rotation(sensor_in_body.z());
  Eigen::Index row = 0;
  for (size_t k = 0; k < features.size(); ++k) {
    const LaserFeature& f = features[k];
    const Point2 p = sensor_in_body.head<2>() + R * f.position_m;
    const double r2 = p.squaredNorm();
    if (!(r2 > 0.0)) continue;  // at the body origin: no bearing
    const Matrix2 C = RangeBearingCovarianceFromXy(p, R * f.covariance_xy * R.transpose());
    out.z(row, 0) = std::sqrt(r2);
    out.z(row, 1) = std::atan2(p.y(), p.x());
    out.covariance.push_back(0.5 * (C + C.transpose()));
    out.feature_index.push_back(static_cast<int>(k));
    ++row;
  }
  out.z.conservativeResize(row, 2);
  return out;
}

LaserFeatureSummary ExtractLaserFeatures(const Eigen::VectorXd& ranges_m,
                                         const Eigen::VectorXd& angles_rad,
                                         const LaserFeatureOptions& options) {
  options.Validate();
  if (ranges_m.size() != angles_rad.size()) {
    throw std::invalid_argument("ExtractLaserFeatures: ranges and angles differ in length (" +
                                std::to_string(ranges_m.size()) + " vs " +
                                std::to_string(angles_rad.size()) + ")");
  }
  const Eigen::Index n_beams = ranges_m.size();
  double direction = 0.0;
  for (Eigen::Index i = 1; i < n_beams; ++i) {
    const double step = angles_rad(i) - angles_rad(i - 1);
    if (!std::isfinite(step) || step == 0.0 || (direction != 0.0 && step * direction < 0.0)) {
      throw std::invalid_argument("ExtractLaserFeatures: angles must be strictly monotonic");
    }
    direction = step;
  }
  LaserFeatureSummary summary;
  if (n_beams < 2) return summary;
  const double beam_step_rad =
      std::abs(angles_rad(n_beams - 1) - angles_rad(0)) / static_cast<double>(n_beams - 1);

  Matrix2 covariance_rb = Matrix2::Zero();
  covariance_rb(0, 0) = options.range_sigma_m * options.range_sigma_m;
  covariance_rb(1, 1) = options.bearing_sigma_rad * options.bearing_sigma_rad;

  // 1. Segmentation.
  std::vector<std::vector<ScanPoint>> clusters;
  std::vector<ScanPoint> current;
  const auto close_cluster = [&]() {
    if (current.empty()) return;
    if (static_cast<int>(current.size()) >= options.min_cluster_points) {
      clusters.push_back(std::move(current));
    } else {
      ++summary.num_discarded_clusters;
    }
    current.clear();
  };
  const double sin_incidence = std::sin(options.breakpoint_incidence_rad);
  for (Eigen::Index i = 0; i < n_beams; ++i) {
    const double r = ranges_m(i);
    if (!std::isfinite(r) || r < options.min_range_m || r >= options.max_range_m) continue;
    ++summary.num_valid_returns;
    const double theta = angles_rad(i);
    ScanPoint sp{Point2(r * std::cos(theta), r * std::sin(theta)),
                 XyCovarianceFromRangeBearing(r, theta, covariance_rb), r, theta,
                 static_cast<int>(i)};
    if (!current.empty()) {
      const ScanPoint& prev = current.back();
      const int missing = sp.beam - prev.beam - 1;
      const double dphi = std::abs(theta - prev.angle);
      const double denom = std::sin(options.breakpoint_incidence_rad - dphi);
      const double threshold =
          denom > 1e-3 * sin_incidence ? prev.range * std::sin(dphi) / denom : prev.range;
      const double gap = (sp.p - prev.p).norm();
      if (missing > options.max_missing_beams || gap > threshold + 3.0 * options.range_sigma_m) {
        close_cluster();
      }
    }
    current.push_back(sp);
  }
  close_cluster();

  std::vector<LaserFeature> corners;
  for (size_t c = 0; c < clusters.size(); ++c) {
    const std::vector<ScanPoint>& cluster = clusters[c];
    summary.clusters.push_back(
        LaserCluster{cluster.front().beam, cluster.back().beam, static_cast<int>(cluster.size())});
    const double extent = (cluster.back().p - cluster.front().p).norm();
    // 2. Small clusters: point features.
    if (extent <= options.max_point_extent_m) {
      if (IsFlatPiece(cluster, extent, options.flat_point_tolerance_m)) {
        ++summary.num_discarded_clusters;
      } else {
        summary.features.push_back(MakePointFeature(cluster, beam_step_rad, options));
      }
      continue;
    }
    // 3. Lines by split-and-merge.
    std::vector<LaserLine> cluster_lines;
    const std::vector<std::pair<int, int>> runs = SplitAndMerge(cluster, options);
    for (size_t k = 0; k < runs.size(); ++k) {
      // A return at the boundary between two runs lies near both lines (it is where the
      // corner is) and biases whichever line it is given to; it is left out of both fits.
      const int first = runs[k].first + (k > 0 ? 1 : 0);
      const int last = runs[k].second - (k + 1 < runs.size() ? 1 : 0);
      if (last - first + 1 < options.min_line_points) continue;
      LaserLine line = FitRun(cluster, first, last);
      if ((line.end_m - line.start_m).norm() < options.min_line_length_m) continue;
      line.cluster = static_cast<int>(c);
      cluster_lines.push_back(line);
    }
    // 4. Corners between consecutive lines of the cluster.
    for (size_t k = 0; k + 1 < cluster_lines.size(); ++k) {
      const LaserLine& a = cluster_lines[k];
      const LaserLine& b = cluster_lines[k + 1];
      double angle = std::abs(WrapAngle(a.alpha_rad - b.alpha_rad));
      if (angle > 0.5 * kPi) angle = kPi - angle;
      if (angle < options.min_corner_angle_rad) continue;
      Point2 p;
      Matrix2 cov_xy;
      if (!IntersectLines(a, b, &p, &cov_xy)) continue;
      if ((a.end_m - p).norm() > options.max_corner_gap_m ||
          (b.start_m - p).norm() > options.max_corner_gap_m) {
        continue;
      }
      LaserFeature f;
      f.kind = LaserFeatureKind::kCorner;
      f.position_m = p;
      f.range_m = p.norm();
      f.bearing_rad = std::atan2(p.y(), p.x());
      f.covariance_xy = cov_xy;
      f.covariance_range_bearing = RangeBearingCovarianceFromXy(p, cov_xy);
      f.corner_angle_rad = angle;
      f.first_beam = a.first_beam;
      f.last_beam = b.last_beam;
      corners.push_back(f);
    }
    summary.lines.insert(summary.lines.end(), cluster_lines.begin(), cluster_lines.end());
  }
  summary.features.insert(summary.features.end(), corners.begin(), corners.end());
  return summary;
}

}  // namespace cslam
