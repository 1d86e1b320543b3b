// Point features from one 2D laser scan (or a horizontal slice of a 3D scan).
//
// The pipeline, in the sensor frame (x forward, y left, bearing counter-clockwise from x):
// 1. Segmentation by range jumps: consecutive valid returns belong to the same cluster unless
//    the distance between them exceeds the adaptive breakpoint threshold of Borges & Aldon
//    (2004), D_max = r_{i-1} sin(dphi) / sin(lambda - dphi) + 3 sigma_r, i.e. the gap a
//    surface seen at the grazing angle lambda would leave, plus noise; or too many beams
//    without an echo lie between them.
// 2. Small clusters (extent below a threshold) become point features: a buoy, a pile, a
//    moored dinghy. The scanner only sees the near side of such an object, so the centroid of
//    the returns is biased towards the sensor; modelling the object as a circle of radius R
//    (estimated from the cluster's angular width), the mean depth of uniformly sampled
//    visible surface lies pi R / 4 in front of the centre, and the feature is pushed back
//    along its bearing by that amount.
// 3. Larger clusters are split into straight runs by split-and-merge (iterative end-point
//    fit), each run fitted as a line by total least squares with the first-order covariance
//    of its (alpha, d) parameters from the per-point range-bearing noise.
// 4. Two consecutive lines of one cluster that meet at a clear angle, with their adjacent
//    ends close to their intersection, give a corner feature (a barge's corner, the end of a
//    pier) whose covariance follows from the two lines' covariances.
// Every feature carries its (range, bearing) and a 2x2 covariance of (range, bearing) in
// that order, which is what a range-bearing EKF update consumes.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "cslam/se2.h"

namespace cslam {

struct LaserFeatureOptions {
  // Returns closer than this are treated as invalid (the scanner's own housing, spray).
  double min_range_m = 0.1;
  // Returns at or beyond this are "no echo" (SICK reports 0 or its maximum for those).
  double max_range_m = 80.0;
  // Standard deviation of one range measurement, metres.
  double range_sigma_m = 0.03;
  // Standard deviation of one beam's bearing, radians (encoder jitter, beam divergence).
  double bearing_sigma_rad = 0.002;
  // Grazing angle lambda of the adaptive breakpoint detector: a surface seen more obliquely
  // than this is allowed to break into separate clusters, radians.
  double breakpoint_incidence_rad = 0.17;
  // Consecutive valid returns separated by more than this many beams without echo are
  // always in different clusters.
  int max_missing_beams = 2;
  // Clusters with fewer returns are discarded as clutter (spray, birds, wave tops).
  int min_cluster_points = 3;
  // Clusters whose extent (distance between first and last return) is at most this become
  // point features; larger ones are searched for lines, metres.
  double max_point_extent_m = 1.5;
  // A small cluster whose returns all lie within this distance of the chord between its
  // end returns, while the chord is longer than four times it, is a piece of a flat
  // surface (a wall or hull side cut short by occlusion or grazing incidence), not a round
  // object: it gives no point feature (the circle model would put one inside the wall).
  // Metres; 0 keeps every small cluster.
  double flat_point_tolerance_m = 0.0;
  // Correct point features for the visible surface with the circle model (see step 2).
  bool circle_correction = true;
  // Standard deviation of the circle model's error (real objects are not circles), as a
  // fraction of the applied correction; it is added to the point feature's range variance.
  double point_shape_sigma_fraction = 0.25;
  // Split-and-merge: a run is split while a return lies farther than this from the chord
  // through its ends, and adjacent runs are merged when the merged fit stays within it, m.
  double line_split_distance_m = 0.15;
  // A fitted line needs at least this many returns...
  int min_line_points = 6;
  // ...and at least this length between its projected end points, metres.
  double min_line_length_m = 1.0;
  // Two consecutive lines meeting at an angle (between their directions, folded to
  // [0, pi/2]) below this do not form a corner, radians.
  double min_corner_angle_rad = 0.5;
  // The adjacent ends of the two lines must each lie within this of their intersection, m.
  double max_corner_gap_m = 0.5;

  // Throws std::invalid_argument naming the first field that is out of range.
  void Validate() const;
};

enum class LaserFeatureKind { kPoint = 0, kCorner = 1 };

struct LaserFeature {
  LaserFeatureKind kind = LaserFeatureKind::kPoint;
  Point2 position_m = Point2::Zero();  // in the sensor frame
  double range_m = 0.0;
  double bearing_rad = 0.0;
  // Covariance of (range_m, bearing_rad).
  Matrix2 covariance_range_bearing = Matrix2::Zero();
  // Covariance of position_m (the same uncertainty in Cartesian form).
  Matrix2 covariance_xy = Matrix2::Zero();
  // Point features: the fitted object radius (0 without circle correction). Corners: 0.
  double radius_m = 0.0;
  // Corners: the angle between the two lines, folded to [0, pi/2]. Points: 0.
  double corner_angle_rad = 0.0;
  // Beam indices of the supporting returns (inclusive).
  int first_beam = 0;
  int last_beam = 0;
};

// A line x cos(alpha) + y sin(alpha) = d in the sensor frame, d >= 0.
struct LaserLine {
  double alpha_rad = 0.0;
  double d_m = 0.0;
  // Covariance of (alpha_rad, d_m).
  Matrix2 covariance_alpha_d = Matrix2::Zero();
  // End points: the first and last supporting returns projected onto the line.
  Point2 start_m = Point2::Zero();
  Point2 end_m = Point2::Zero();
  double rms_residual_m = 0.0;
  int first_beam = 0;
  int last_beam = 0;
  int cluster = 0;  // index into LaserFeatureSummary::clusters
};

struct LaserCluster {
  int first_beam = 0;
  int last_beam = 0;
  int num_points = 0;
};

struct LaserFeatureSummary {
  std::vector<LaserFeature> features;  // point features first (in beam order), then corners
  std::vector<LaserLine> lines;
  std::vector<LaserCluster> clusters;  // every cluster kept (>= min_cluster_points)
  int num_valid_returns = 0;
  int num_discarded_clusters = 0;  // below min_cluster_points, or flat pieces (see options)
};

// Extracts features from one scan. ranges_m and angles_rad have the same length; angles
// must be strictly monotonic (either direction). Non-finite ranges are "no echo".
// Throws std::invalid_argument on mismatched sizes, non-monotonic angles or bad options.
LaserFeatureSummary ExtractLaserFeatures(const Eigen::VectorXd& ranges_m,
                                         const Eigen::VectorXd& angles_rad,
                                         const LaserFeatureOptions& options = {});

// Total least-squares line fit through points (rows) with per-point covariances: returns
// the line with the first-order covariance of (alpha, d). Exposed for tests.
// Throws std::invalid_argument with fewer than 2 points or mismatched sizes.
LaserLine FitLineTotalLeastSquares(const std::vector<Point2>& points,
                                   const std::vector<Matrix2>& point_covariances);

// Intersection of two lines with the covariance of the point, from the lines' covariances
// (independent). Returns false (and leaves outputs untouched) for near-parallel lines.
bool IntersectLines(const LaserLine& a, const LaserLine& b, Point2* point_m,
                    Matrix2* covariance_xy);

// Covariance of (range, bearing) of a point of the sensor frame from its Cartesian one.
Matrix2 RangeBearingCovarianceFromXy(const Point2& point_m, const Matrix2& covariance_xy);

// Features as range-bearing observations from the origin of the frame the sensor is mounted
// in (the vehicle body), what an EKF update consumes: p = sensor_in_body (+) position_m,
// C = R C_xy R^T, then the polar Jacobian. Rows in the order of `features`; a feature at
// the body origin (undefined bearing) is left out and its index is not in feature_index.
struct RangeBearingObservations {
  Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> z;  // rows: range_m, bearing_rad
  std::vector<Matrix2> covariance;                              // one per row, symmetric
  std::vector<int> feature_index;                               // row -> index in features
};
RangeBearingObservations FeaturesAsRangeBearing(const std::vector<LaserFeature>& features,
                                                const Pose2& sensor_in_body);

}  // namespace cslam
