// 2D laser scan matching for the graph-SLAM front end (docs/graph-slam.md).
//
// Two matchers over one reference map of points with normals:
//  * MatchScan: point-to-line ICP (Censi's PL-ICP objective) seeded by a pose guess. Each
//    round associates every scan point with its nearest map point and minimizes
//      0.5 sum_i rho(r_i^2 / sigma^2) + 0.5 (Log(P^-1 T))^T Omega_p Log(P^-1 T),
//      r_i = n_j^T (T (+) p_i - q_j),
//    with Ceres (Huber rho), the optional prior P (the odometry) weighting the motion along
//    directions the scene does not constrain (a corridor). The information of the result is
//    that of the final objective at its optimum, in the right-perturbation tangent space
//    T (+) d = T Exp(d) of the pose graph: H = sum_i w_i J_i^T J_i / s^2 + Omega_p, where
//    J_i = dr_i/dd, w_i the Huber weight and s^2 the weighted residual variance of this very
//    match (floored by the range noise), divided by the number of points whose errors are
//    correlated through a shared normal (IcpOptions::correlated_points). So a good match in a
//    feature-rich room is stiff, a corridor is soft along its axis, and no edge has a constant
//    information.
//  * CorrelativeSearch: exhaustive search over a window of (x, y, theta) on a likelihood
//    grid of the map (Olson, ICRA 2009), exact by branch and bound over a pyramid of blocks,
//    for loop closures whose prior guess is metres off. It also reports the best score of a
//    distinct second hypothesis, so ambiguous places (two identical doors) are rejected.
//
// Poses are (x_m, y_m, psi_rad) of the scan's frame in the map's frame.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "cslam/se2.h"

namespace cslam {

using Points2 = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

struct NormalOptions {
  // The line is fitted to the neighbours within max_neighbour_m of the point, looking at most
  // half_window beams to each side: a span fixed in metres, so close walls (dense beams) get
  // as good a normal as far ones.
  int half_window = 8;            // beams looked at on each side (>= 1)
  double max_neighbour_m = 0.25;  // neighbours farther than this from the point are not used
  double max_line_rms_m = 0.03;   // points whose neighbourhood is not a line get no normal
  void validate() const;          // throws std::invalid_argument naming the bad field
};

// Unit normals of an ordered scan (consecutive rows are consecutive beams), from a line
// fitted to each point's neighbours along the scan; `valid` is 0 where there is none.
// Normals point towards the sensor origin (so n . p < 0).
void ScanNormals(const Points2& points, const NormalOptions& options, Points2* normals,
                 std::vector<std::uint8_t>* valid);

// Reference points with normals in one frame, hashed on a uniform grid for nearest
// neighbours within a fixed radius.
class PointMap {
 public:
  // Throws std::invalid_argument if the sizes differ or cell_m is not positive.
  PointMap(const Points2& points, const Points2& normals, double cell_m);
  // Index of the nearest point within max_distance_m of p, or -1.
  int Nearest(const Point2& p, double max_distance_m) const;
  const Points2& points() const { return points_; }
  const Points2& normals() const { return normals_; }
  std::size_t size() const { return static_cast<std::size_t>(points_.rows()); }

 private:
  std::int64_t Key(int cx, int cy) const;
  Points2 points_;
  Points2 normals_;
  double cell_m_;
  double x0_ = 0.0, y0_ = 0.0;
  int nx_ = 0, ny_ = 0;
  std::vector<int>
      cell_start_;  // CSR over cells: points of cell c are order_[start[c]..start[c+1])
  std::vector<int> order_;
};

struct IcpOptions {
  int max_rounds = 30;                 // association + Ceres solve rounds (>= 1)
  int solver_iterations = 5;           // Ceres iterations per round (>= 1)
  double max_correspondence_m = 0.5;   // first round's association radius
  double min_correspondence_m = 0.15;  // the radius shrinks to this (<= max_correspondence_m)
  double huber_m = 0.05;               // Huber width of the point-to-line residual (> 0)
  double min_sigma_m = 0.01;           // floor of the residual sigma for the information
  // Neighbouring residuals share the error of the normal fitted over their neighbourhood
  // (and of the local map's alignment), so N residuals carry the information of fewer
  // independent ones: the information is divided by this (>= 1).
  double correlated_points = 8.0;
  double inlier_m = 0.1;          // a point is an inlier if its residual is within this
  int min_correspondences = 30;   // fewer: no match
  double convergence_m = 1e-4;    // stop when a round moves less than this ...
  double convergence_rad = 1e-5;  // ... and turns less than this
  void validate() const;          // throws std::invalid_argument naming the bad field
};

struct ScanMatch {
  bool ok = false;                        // false: too few correspondences (pose = the guess)
  std::string reason;                     // "ok" or why not
  Pose2 pose = Pose2::Zero();             // the scan's frame in the map frame
  Matrix3 information = Matrix3::Zero();  // of `pose`, right-perturbation tangent (see top)
  int correspondences = 0;                // associated points in the last round
  int inliers = 0;                        // points with |r| <= inlier_m at the result
  double fitness = 0.0;                   // inliers / scan points
  double rms_m = 0.0;                     // RMS point-to-line residual of the inliers
  double sigma_m = 0.0;                   // residual sigma used for the information
  int rounds = 0;
};

// Point-to-line ICP of `scan` (points in the scan frame) against `map` from `guess`. With a
// non-zero `prior_information` (right-perturbation tangent at `prior`), the prior term above
// is added. Throws std::invalid_argument on bad options or a non-finite guess.
ScanMatch MatchScan(const PointMap& map, const Points2& scan, const Pose2& guess,
                    const IcpOptions& options, const Pose2& prior = Pose2::Zero(),
                    const Matrix3& prior_information = Matrix3::Zero());

// Point-to-line residuals of `scan` at `pose` against the map points `targets` with their
// normals, and their Jacobians for the right perturbation pose (+) d (N x 3). For tests and
// for the information; `targets` and `target_normals` are paired row by row with `scan`.
Eigen::VectorXd PointToLineResiduals(const Points2& scan, const Points2& targets,
                                     const Points2& target_normals, const Pose2& pose,
                                     Eigen::Matrix<double, Eigen::Dynamic, 3>* J = nullptr);

struct CorrelativeOptions {
  double window_xy_m = 2.0;       // search +- this in x and y around the guess (> 0)
  double window_theta_rad = 0.4;  // ... and +- this in heading (>= 0)
  double resolution_m = 0.1;      // fine grid cell (> 0); ICP refines below it
  int coarse_factor = 4;          // coarse cells are this many fine cells (>= 2)
  double theta_step_rad = 0.01;   // heading step; 0 picks resolution / (max scan range)
  double sigma_m = 0.1;           // likelihood kernel width (> 0)
  double distinct_m = 0.5;        // a second hypothesis is this far in position ...
  double distinct_rad = 0.2;      // ... or this far in heading from the best
  double second_ratio = 0.85;     // second hypotheses scoring above this x best are found
  int max_points = 200;           // the scan is thinned to at most this many points
  void validate() const;          // throws std::invalid_argument naming the bad field
};

struct CorrelativeResult {
  Pose2 pose = Pose2::Zero();  // best pose on the fine grid
  double score = 0.0;          // mean likelihood of the scan points there, in [0, 1]
  double second_score = 0.0;   // best distinct hypothesis (0 if none above second_ratio x best)
  Pose2 second_pose = Pose2::Zero();
  std::int64_t evaluated = 0;  // fine poses scored (for the benches)
};

// Exhaustive search of `scan` over the window around `guess` against the map points.
CorrelativeResult CorrelativeSearch(const Points2& map_points, const Points2& scan,
                                    const Pose2& guess, const CorrelativeOptions& options);

}  // namespace cslam
