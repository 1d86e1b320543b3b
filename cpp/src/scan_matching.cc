#include "cslam/scan_matching.h"

#include <ceres/ceres.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <queue>
#include <stdexcept>
#include <utility>

#include "validation.h"

namespace cslam {
namespace {

// (-p_y, p_x): d(R(w) p)/dw at w = 0.
Point2 Perp(const Point2& p) { return Point2(-p.y(), p.x()); }

// One point-to-line residual n^T (R(psi) p + t - q) on the raw (x, y, psi) block.
class PointToLineCost final : public ceres::SizedCostFunction<1, 3> {
 public:
  PointToLineCost(const Point2& p, const Point2& q, const Point2& n) : p_(p), q_(q), n_(n) {}
  bool Evaluate(double const* const* x, double* r, double** J) const override {
    const double c = std::cos(x[0][2]);
    const double s = std::sin(x[0][2]);
    const Point2 rp(c * p_.x() - s * p_.y(), s * p_.x() + c * p_.y());
    r[0] = n_.dot(rp + Point2(x[0][0], x[0][1]) - q_);
    if (J != nullptr && J[0] != nullptr) {
      J[0][0] = n_.x();
      J[0][1] = n_.y();
      J[0][2] = n_.dot(Perp(rp));
    }
    return true;
  }

 private:
  Point2 p_, q_, n_;
};

// The odometry prior S Log(P^-1 T), S^T S = Omega_p, on the raw (x, y, psi) block.
class PriorCost final : public ceres::SizedCostFunction<3, 3> {
 public:
  PriorCost(const Pose2& prior, const Matrix3& sqrt_information)
      : prior_(prior), sqrt_information_(sqrt_information) {}
  bool Evaluate(double const* const* x, double* r, double** J) const override {
    const Pose2 t(x[0][0], x[0][1], x[0][2]);
    Matrix3 J_between_t;
    const Pose2 d = Between(prior_, t, nullptr, &J_between_t);
    Matrix3 J_log_d;
    const Tangent2 e = Log(d, &J_log_d);
    Eigen::Map<Eigen::Vector3d> residual(r);
    residual = sqrt_information_ * e;
    if (J != nullptr && J[0] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> jacobian(J[0]);
      jacobian = sqrt_information_ * J_log_d * J_between_t;
    }
    return true;
  }

 private:
  Pose2 prior_;
  Matrix3 sqrt_information_;
};

// d Log(P^-1 T Exp(d)) / dd at d = 0: the prior residual in the right-perturbation tangent.
Matrix3 PriorTangentJacobian(const Pose2& prior, const Pose2& pose) {
  const Pose2 a = Between(prior, pose);
  Matrix3 J_compose_b;
  Compose(a, Pose2::Zero(), nullptr, &J_compose_b);
  Matrix3 J_exp;
  Exp(Tangent2::Zero(), &J_exp);
  Matrix3 J_log;
  Log(a, &J_log);
  return J_log * J_compose_b * J_exp;
}

Matrix3 UpperSqrt(const Matrix3& information) {
  const Eigen::LLT<Matrix3> llt(information);
  if (llt.info() != Eigen::Success) {
    throw std::invalid_argument("prior_information must be positive definite (or zero)");
  }
  return llt.matrixU();
}

struct Pair {
  int scan_index;
  int map_index;
};

std::vector<Pair> Associate(const PointMap& map, const Points2& scan, const Pose2& pose,
                            double radius_m) {
  std::vector<Pair> pairs;
  pairs.reserve(static_cast<std::size_t>(scan.rows()));
  const Matrix2 R = Rotation(pose(2));
  for (Eigen::Index i = 0; i < scan.rows(); ++i) {
    const Point2 q = R * scan.row(i).transpose() + pose.head<2>();
    const int j = map.Nearest(q, radius_m);
    if (j >= 0) pairs.push_back({static_cast<int>(i), j});
  }
  return pairs;
}

}  // namespace

void NormalOptions::validate() const {
  Require(half_window >= 1, "NormalOptions.half_window must be >= 1");
  Require(max_neighbour_m > 0.0, "NormalOptions.max_neighbour_m must be > 0");
  Require(max_line_rms_m > 0.0, "NormalOptions.max_line_rms_m must be > 0");
}

void ScanNormals(const Points2& points, const NormalOptions& options, Points2* normals,
                 std::vector<std::uint8_t>* valid) {
  options.validate();
  const Eigen::Index n = points.rows();
  normals->setZero(n, 2);
  valid->assign(static_cast<std::size_t>(n), 0);
  const double max_d2 = options.max_neighbour_m * options.max_neighbour_m;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Point2 pi = points.row(i).transpose();
    Point2 sum = Point2::Zero();
    Matrix2 sum_sq = Matrix2::Zero();
    int count = 0;
    const Eigen::Index lo = std::max<Eigen::Index>(0, i - options.half_window);
    const Eigen::Index hi = std::min<Eigen::Index>(n - 1, i + options.half_window);
    for (Eigen::Index j = lo; j <= hi; ++j) {
      const Point2 pj = points.row(j).transpose();
      if ((pj - pi).squaredNorm() > max_d2) continue;
      sum += pj;
      sum_sq += pj * pj.transpose();
      ++count;
    }
    if (count < 3) continue;
    const Point2 mean = sum / count;
    const Matrix2 cov = sum_sq / count - mean * mean.transpose();
    const Eigen::SelfAdjointEigenSolver<Matrix2> eig(cov);
    if (std::sqrt(std::max(0.0, eig.eigenvalues()(0))) > options.max_line_rms_m) continue;
    Point2 normal = eig.eigenvectors().col(0).normalized();
    if (normal.dot(pi) > 0.0) normal = -normal;
    normals->row(i) = normal.transpose();
    (*valid)[static_cast<std::size_t>(i)] = 1;
  }
}

PointMap::PointMap(const Points2& points, const Points2& normals, double cell_m)
    : points_(points), normals_(normals), cell_m_(cell_m) {
  Require(points.rows() == normals.rows(), "PointMap: points and normals differ in size");
  Require(cell_m > 0.0, "PointMap: cell_m must be > 0");
  Require(points.allFinite() && normals.allFinite(), "PointMap: non-finite point or normal");
  if (points.rows() == 0) return;
  x0_ = points.col(0).minCoeff();
  y0_ = points.col(1).minCoeff();
  nx_ = static_cast<int>((points.col(0).maxCoeff() - x0_) / cell_m) + 1;
  ny_ = static_cast<int>((points.col(1).maxCoeff() - y0_) / cell_m) + 1;
  const std::size_t cells = static_cast<std::size_t>(nx_) * static_cast<std::size_t>(ny_);
  Require(cells < (std::size_t{1} << 28), "PointMap: extent too large for cell_m");
  std::vector<int> key(static_cast<std::size_t>(points.rows()));
  cell_start_.assign(cells + 1, 0);
  for (Eigen::Index i = 0; i < points.rows(); ++i) {
    const int cx = static_cast<int>((points(i, 0) - x0_) / cell_m);
    const int cy = static_cast<int>((points(i, 1) - y0_) / cell_m);
    key[static_cast<std::size_t>(i)] = static_cast<int>(Key(cx, cy));
    ++cell_start_[static_cast<std::size_t>(key[static_cast<std::size_t>(i)]) + 1];
  }
  for (std::size_t c = 0; c < cells; ++c) cell_start_[c + 1] += cell_start_[c];
  order_.resize(key.size());
  std::vector<int> fill(cell_start_.begin(), cell_start_.end() - 1);
  for (std::size_t i = 0; i < key.size(); ++i) {
    order_[static_cast<std::size_t>(fill[static_cast<std::size_t>(key[i])]++)] =
        static_cast<int>(i);
  }
}

std::int64_t PointMap::Key(int cx, int cy) const {
  return static_cast<std::int64_t>(cy) * nx_ + cx;
}

int PointMap::Nearest(const Point2& p, double max_distance_m) const {
  if (points_.rows() == 0) return -1;
  const int reach = static_cast<int>(std::ceil(max_distance_m / cell_m_));
  const int cx = static_cast<int>(std::floor((p.x() - x0_) / cell_m_));
  const int cy = static_cast<int>(std::floor((p.y() - y0_) / cell_m_));
  double best = max_distance_m * max_distance_m;
  int best_index = -1;
  for (int y = std::max(0, cy - reach); y <= std::min(ny_ - 1, cy + reach); ++y) {
    for (int x = std::max(0, cx - reach); x <= std::min(nx_ - 1, cx + reach); ++x) {
      const auto c = static_cast<std::size_t>(Key(x, y));
      for (int k = cell_start_[c]; k < cell_start_[c + 1]; ++k) {
        const int i = order_[static_cast<std::size_t>(k)];
        const double d2 = (points_.row(i).transpose() - p).squaredNorm();
        if (d2 <= best) {
          best = d2;
          best_index = i;
        }
      }
    }
  }
  return best_index;
}

void IcpOptions::validate() const {
  Require(max_rounds >= 1, "IcpOptions.max_rounds must be >= 1");
  Require(solver_iterations >= 1, "IcpOptions.solver_iterations must be >= 1");
  Require(min_correspondence_m > 0.0, "IcpOptions.min_correspondence_m must be > 0");
  Require(max_correspondence_m >= min_correspondence_m,
          "IcpOptions.max_correspondence_m must be >= min_correspondence_m");
  Require(huber_m > 0.0, "IcpOptions.huber_m must be > 0");
  Require(min_sigma_m > 0.0, "IcpOptions.min_sigma_m must be > 0");
  Require(correlated_points >= 1.0, "IcpOptions.correlated_points must be >= 1");
  Require(inlier_m > 0.0, "IcpOptions.inlier_m must be > 0");
  Require(min_correspondences >= 3, "IcpOptions.min_correspondences must be >= 3");
  Require(convergence_m > 0.0 && convergence_rad > 0.0,
          "IcpOptions.convergence_m and convergence_rad must be > 0");
}

Eigen::VectorXd PointToLineResiduals(const Points2& scan, const Points2& targets,
                                     const Points2& target_normals, const Pose2& pose,
                                     Eigen::Matrix<double, Eigen::Dynamic, 3>* J) {
  Require(scan.rows() == targets.rows() && scan.rows() == target_normals.rows(),
          "PointToLineResiduals: scan, targets and normals differ in size");
  const Matrix2 R = Rotation(pose(2));
  Eigen::VectorXd r(scan.rows());
  if (J != nullptr) J->resize(scan.rows(), 3);
  for (Eigen::Index i = 0; i < scan.rows(); ++i) {
    const Point2 p = scan.row(i).transpose();
    const Point2 n = target_normals.row(i).transpose();
    r(i) = n.dot(R * p + pose.head<2>() - targets.row(i).transpose());
    if (J != nullptr) {
      // T Exp(d) p = t + R (p + v + w perp(p)) to first order in d = (v, w).
      const Point2 rn = R.transpose() * n;
      J->row(i) << rn.x(), rn.y(), rn.dot(Perp(p));
    }
  }
  return r;
}

// The pairs' residuals at `pose` with their Jacobians, and the Huber IRLS weight of each.
struct WeightedResiduals {
  Eigen::VectorXd r;
  Eigen::Matrix<double, Eigen::Dynamic, 3> J;
  Eigen::VectorXd w;
};

WeightedResiduals Residuals(const PointMap& map, const Points2& scan,
                            const std::vector<Pair>& pairs, const Pose2& pose, double huber_m) {
  Points2 p(pairs.size(), 2), q(pairs.size(), 2), n(pairs.size(), 2);
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    const auto row = static_cast<Eigen::Index>(k);
    p.row(row) = scan.row(pairs[k].scan_index);
    q.row(row) = map.points().row(pairs[k].map_index);
    n.row(row) = map.normals().row(pairs[k].map_index);
  }
  WeightedResiduals out;
  out.r = PointToLineResiduals(p, q, n, pose, &out.J);
  // Huber's IRLS weight: the residual's share of the robust objective's curvature.
  out.w =
      out.r.cwiseAbs().unaryExpr([huber_m](double a) { return a <= huber_m ? 1.0 : huber_m / a; });
  return out;
}

// The residual sigma of one point (Huber-weighted, 3 degrees of freedom taken), floored.
double ResidualSigma(const WeightedResiduals& res, const IcpOptions& options) {
  const double weighted_sq = res.w.dot(res.r.cwiseAbs2());
  const double variance = weighted_sq / std::max(1.0, res.w.sum() - 3.0);
  return std::max(options.min_sigma_m, std::sqrt(variance));
}

ScanMatch MatchScan(const PointMap& map, const Points2& scan, const Pose2& guess,
                    const IcpOptions& options, const Pose2& prior,
                    const Matrix3& prior_information) {
  options.validate();
  Require(guess.allFinite() && prior.allFinite(), "MatchScan: non-finite guess or prior");
  Require(prior_information.allFinite(), "MatchScan: non-finite prior_information");
  const bool use_prior = !prior_information.isZero(0.0);
  const Matrix3 prior_sqrt = use_prior ? UpperSqrt(prior_information) : Matrix3::Zero();

  ScanMatch out;
  out.pose = guess;
  double x[3] = {guess(0), guess(1), guess(2)};
  double radius = options.max_correspondence_m;
  std::vector<Pair> pairs;
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = options.solver_iterations;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  so.num_threads = 1;
  for (int round = 0; round < options.max_rounds; ++round) {
    const Pose2 before(x[0], x[1], x[2]);
    pairs = Associate(map, scan, before, radius);
    out.rounds = round + 1;
    if (static_cast<int>(pairs.size()) < options.min_correspondences) {
      out.ok = false;
      out.reason = "too few correspondences";
      out.correspondences = static_cast<int>(pairs.size());
      return out;
    }
    ceres::Problem::Options po;
    po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    ceres::Problem problem(po);
    ceres::HuberLoss huber(options.huber_m);
    for (const Pair& pr : pairs) {
      problem.AddResidualBlock(new PointToLineCost(scan.row(pr.scan_index).transpose(),
                                                   map.points().row(pr.map_index).transpose(),
                                                   map.normals().row(pr.map_index).transpose()),
                               &huber, x);
    }
    if (use_prior) {
      // The point residuals enter in metres, unwhitened; the prior must be weighed against
      // them as the reported information weighs them, each point worth
      // 1 / (sigma^2 correlated_points): so its whitened residual is scaled back into metres by
      // sigma sqrt(correlated_points), sigma from this round's association. Without it, a
      // prior of a few centiradians outweighs a whole scan's heading evidence, and the
      // match follows a biased odometry.
      const double sigma =
          ResidualSigma(Residuals(map, scan, pairs, before, options.huber_m), options);
      const Matrix3 scaled = prior_sqrt * (sigma * std::sqrt(options.correlated_points));
      problem.AddResidualBlock(new PriorCost(prior, scaled), nullptr, x);
    }
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    x[2] = WrapAngle(x[2]);
    const Pose2 step = Between(before, Pose2(x[0], x[1], x[2]));
    const bool small = step.head<2>().norm() < options.convergence_m &&
                       std::abs(step(2)) < options.convergence_rad;
    if (small && radius <= options.min_correspondence_m) break;
    radius = std::max(options.min_correspondence_m, 0.6 * radius);
  }
  out.pose = Pose2(x[0], x[1], x[2]);

  // The information of the final objective at its optimum, from the final association.
  pairs = Associate(map, scan, out.pose, options.min_correspondence_m);
  out.correspondences = static_cast<int>(pairs.size());
  if (out.correspondences < options.min_correspondences) {
    out.ok = false;
    out.reason = "too few correspondences";
    return out;
  }
  const WeightedResiduals res = Residuals(map, scan, pairs, out.pose, options.huber_m);
  Matrix3 H = Matrix3::Zero();
  double inlier_sq = 0.0;
  for (Eigen::Index i = 0; i < res.r.size(); ++i) {
    H += res.w(i) * res.J.row(i).transpose() * res.J.row(i);
    if (std::abs(res.r(i)) <= options.inlier_m) {
      ++out.inliers;
      inlier_sq += res.r(i) * res.r(i);
    }
  }
  out.sigma_m = ResidualSigma(res, options);
  out.information = H / (out.sigma_m * out.sigma_m * options.correlated_points);
  if (use_prior) {
    const Matrix3 Jp = PriorTangentJacobian(prior, out.pose);
    out.information += Jp.transpose() * prior_information * Jp;
  }
  out.information = 0.5 * (out.information + out.information.transpose()).eval();
  out.fitness = scan.rows() > 0 ? static_cast<double>(out.inliers) / scan.rows() : 0.0;
  out.rms_m = out.inliers > 0 ? std::sqrt(inlier_sq / out.inliers) : 0.0;
  out.ok = true;
  out.reason = "ok";
  return out;
}

void CorrelativeOptions::validate() const {
  Require(window_xy_m > 0.0, "CorrelativeOptions.window_xy_m must be > 0");
  Require(window_theta_rad >= 0.0, "CorrelativeOptions.window_theta_rad must be >= 0");
  Require(resolution_m > 0.0, "CorrelativeOptions.resolution_m must be > 0");
  Require(coarse_factor >= 2, "CorrelativeOptions.coarse_factor must be >= 2");
  Require(theta_step_rad >= 0.0, "CorrelativeOptions.theta_step_rad must be >= 0");
  Require(sigma_m > 0.0, "CorrelativeOptions.sigma_m must be > 0");
  Require(distinct_m > 0.0 && distinct_rad > 0.0,
          "CorrelativeOptions.distinct_m and distinct_rad must be > 0");
  Require(second_ratio > 0.0 && second_ratio < 1.0,
          "CorrelativeOptions.second_ratio must be in (0, 1)");
  Require(max_points >= 3, "CorrelativeOptions.max_points must be >= 3");
}

namespace {

// A likelihood grid: exp(-d^2 / 2 sigma^2) of the distance to the nearest map point.
struct Grid {
  double x0 = 0.0, y0 = 0.0, res = 1.0;
  int nx = 0, ny = 0;
  std::vector<float> fine;  // nx * ny
  // levels[k](i, j): max of fine over [i, i + widths[k]) x [j, j + widths[k]).
  std::vector<std::vector<float>> levels;
  std::vector<int> widths;
  std::size_t Index(int cx, int cy) const {
    return static_cast<std::size_t>(cy) * static_cast<std::size_t>(nx) +
           static_cast<std::size_t>(cx);
  }
  float At(const std::vector<float>& g, int cx, int cy) const {
    if (cx < 0 || cy < 0 || cx >= nx || cy >= ny) return 0.0f;
    return g[Index(cx, cy)];
  }
  // An upper bound of fine over the block of level k that starts at (cx, cy), which may
  // start off the grid: the part on it lies in the block that starts at the clamped cell.
  float Bound(std::size_t k, int cx, int cy) const {
    const int width = widths[k];
    if (cx >= nx || cy >= ny || cx + width <= 0 || cy + width <= 0) return 0.0f;
    return levels[k][Index(std::max(cx, 0), std::max(cy, 0))];
  }
};

Grid BuildGrid(const Points2& map_points, const Pose2& guess, double reach_m, int levels,
               const CorrelativeOptions& o) {
  Grid g;
  g.res = o.resolution_m;
  // The grid covers the map points that a scan point can reach from the window, no more.
  double lo_x = guess(0) + reach_m, lo_y = guess(1) + reach_m;
  double hi_x = guess(0) - reach_m, hi_y = guess(1) - reach_m;
  for (Eigen::Index i = 0; i < map_points.rows(); ++i) {
    const double px = map_points(i, 0);
    const double py = map_points(i, 1);
    if (std::abs(px - guess(0)) > reach_m || std::abs(py - guess(1)) > reach_m) continue;
    lo_x = std::min(lo_x, px);
    lo_y = std::min(lo_y, py);
    hi_x = std::max(hi_x, px);
    hi_y = std::max(hi_y, py);
  }
  if (hi_x < lo_x) lo_x = hi_x = guess(0);
  if (hi_y < lo_y) lo_y = hi_y = guess(1);
  // The margin holds the likelihood kernel of the outermost points and a block beside it.
  const double pad = 3.0 * o.sigma_m + (o.coarse_factor + 1) * g.res;
  g.x0 = lo_x - pad;
  g.y0 = lo_y - pad;
  g.nx = static_cast<int>(std::ceil((hi_x - lo_x + 2.0 * pad) / g.res)) + 1;
  g.ny = static_cast<int>(std::ceil((hi_y - lo_y + 2.0 * pad) / g.res)) + 1;
  const auto cells = static_cast<std::size_t>(g.nx) * static_cast<std::size_t>(g.ny);
  Require(cells < (std::size_t{1} << 27), "CorrelativeSearch: window too large for resolution");
  g.fine.assign(cells, 0.0f);
  const int k = static_cast<int>(std::ceil(3.0 * o.sigma_m / g.res));
  const double inv = 1.0 / (2.0 * o.sigma_m * o.sigma_m);
  for (Eigen::Index i = 0; i < map_points.rows(); ++i) {
    const double px = map_points(i, 0);
    const double py = map_points(i, 1);
    const int cx = static_cast<int>(std::floor((px - g.x0) / g.res));
    const int cy = static_cast<int>(std::floor((py - g.y0) / g.res));
    if (cx < -k || cy < -k || cx >= g.nx + k || cy >= g.ny + k) continue;
    for (int y = std::max(0, cy - k); y <= std::min(g.ny - 1, cy + k); ++y) {
      for (int x = std::max(0, cx - k); x <= std::min(g.nx - 1, cx + k); ++x) {
        const double dx = g.x0 + (x + 0.5) * g.res - px;
        const double dy = g.y0 + (y + 0.5) * g.res - py;
        const auto v = static_cast<float>(std::exp(-(dx * dx + dy * dy) * inv));
        float& cell = g.fine[g.Index(x, y)];
        cell = std::max(cell, v);
      }
    }
  }
  // Level 0: the maximum over each block of coarse_factor x coarse_factor fine cells
  // (separable sliding maximum); level k doubles the block of level k - 1 from four of its
  // values. Cells past the high edge count as zero, so each level bounds its whole block.
  const int f = o.coarse_factor;
  std::vector<float> rows(cells, 0.0f);
  for (int y = 0; y < g.ny; ++y) {
    for (int x = 0; x < g.nx; ++x) {
      float m = 0.0f;
      for (int d = 0; d < f && x + d < g.nx; ++d) m = std::max(m, g.At(g.fine, x + d, y));
      rows[g.Index(x, y)] = m;
    }
  }
  g.levels.assign(static_cast<std::size_t>(levels), std::vector<float>(cells, 0.0f));
  g.widths.assign(static_cast<std::size_t>(levels), f);
  for (int y = 0; y < g.ny; ++y) {
    for (int x = 0; x < g.nx; ++x) {
      float m = 0.0f;
      for (int d = 0; d < f && y + d < g.ny; ++d) m = std::max(m, g.At(rows, x, y + d));
      g.levels[0][g.Index(x, y)] = m;
    }
  }
  for (std::size_t k = 1; k < g.levels.size(); ++k) {
    const int h = g.widths[k - 1];
    g.widths[k] = 2 * h;
    const std::vector<float>& below = g.levels[k - 1];
    std::vector<float>& level = g.levels[k];
    for (int y = 0; y < g.ny; ++y) {
      for (int x = 0; x < g.nx; ++x) {
        level[g.Index(x, y)] = std::max(std::max(g.At(below, x, y), g.At(below, x + h, y)),
                                        std::max(g.At(below, x, y + h), g.At(below, x + h, y + h)));
      }
    }
  }
  return g;
}

// A block of offsets of one heading: level k spans widths[k] fine cells in x and y.
struct Candidate {
  double bound;
  int level;
  int theta_index;
  int ox, oy;  // fine offset of the block's first cell
  bool operator<(const Candidate& other) const { return bound < other.bound; }
};

}  // namespace

CorrelativeResult CorrelativeSearch(const Points2& map_points, const Points2& scan,
                                    const Pose2& guess, const CorrelativeOptions& o) {
  o.validate();
  Require(guess.allFinite(), "CorrelativeSearch: non-finite guess");
  Require(scan.rows() >= 3, "CorrelativeSearch: the scan needs at least 3 points");
  // Thin the scan evenly along the beams.
  const Eigen::Index stride = (scan.rows() + o.max_points - 1) / o.max_points;
  std::vector<Point2> pts;
  double max_range = 0.0;
  for (Eigen::Index i = 0; i < scan.rows(); i += stride) {
    pts.emplace_back(scan.row(i).transpose());
    max_range = std::max(max_range, pts.back().norm());
  }
  const double theta_step = o.theta_step_rad > 0.0
                                ? o.theta_step_rad
                                : std::max(1e-3, o.resolution_m / std::max(max_range, 1.0));
  const int n_theta = static_cast<int>(std::floor(o.window_theta_rad / theta_step));
  const int w = static_cast<int>(std::ceil(o.window_xy_m / o.resolution_m));
  const int f = o.coarse_factor;
  // Levels above the blocks of coarse_factor cells until about 16 blocks cover the window,
  // so the first bounds are few and each level prunes the next (Olson, ICRA 2009).
  int levels = 1;
  while (levels < 12 && (f << (levels - 1)) * 4 < 2 * w + 1) ++levels;
  const Grid g =
      BuildGrid(map_points, guess, max_range + o.window_xy_m + o.resolution_m, levels, o);
  const auto top = static_cast<std::size_t>(levels - 1);
  const int top_width = g.widths[top];

  // Fine cells of the rotated scan at zero offset, per heading.
  std::vector<std::vector<std::pair<int, int>>> cells(static_cast<std::size_t>(2 * n_theta + 1));
  const auto bound_of = [&](std::size_t level, int theta_index, int ox, int oy) {
    double bound = 0.0;
    for (const auto& [cx, cy] : cells[static_cast<std::size_t>(theta_index)]) {
      bound += g.Bound(level, cx + ox, cy + oy);
    }
    return bound;
  };
  std::priority_queue<Candidate> queue;
  for (int t = -n_theta; t <= n_theta; ++t) {
    const Matrix2 R = Rotation(guess(2) + t * theta_step);
    auto& c = cells[static_cast<std::size_t>(t + n_theta)];
    c.reserve(pts.size());
    for (const Point2& p : pts) {
      const Point2 q = R * p + guess.head<2>();
      c.emplace_back(static_cast<int>(std::floor((q.x() - g.x0) / g.res)),
                     static_cast<int>(std::floor((q.y() - g.y0) / g.res)));
    }
    for (int oy = -w; oy <= w; oy += top_width) {
      for (int ox = -w; ox <= w; ox += top_width) {
        queue.push({bound_of(top, t + n_theta, ox, oy), levels - 1, t + n_theta, ox, oy});
      }
    }
  }

  // Best first over every level: a block is split (or, at level 0, scored at each of its
  // fine offsets) only while its bound beats second_ratio x the best score, so every block
  // that could hold the optimum or a second hypothesis above that ratio is scored.
  CorrelativeResult out;
  struct Hypothesis {
    double score;
    Pose2 pose;
  };
  std::vector<Hypothesis> blocks;
  double best = -1.0;
  while (!queue.empty()) {
    const Candidate cand = queue.top();
    queue.pop();
    if (cand.bound <= o.second_ratio * best) break;
    if (cand.level > 0) {
      const auto child = static_cast<std::size_t>(cand.level - 1);
      const int h = g.widths[child];
      for (int dy = 0; dy <= h && cand.oy + dy <= w; dy += h) {
        for (int dx = 0; dx <= h && cand.ox + dx <= w; dx += h) {
          const double bound = bound_of(child, cand.theta_index, cand.ox + dx, cand.oy + dy);
          if (bound > o.second_ratio * best) {
            queue.push({bound, cand.level - 1, cand.theta_index, cand.ox + dx, cand.oy + dy});
          }
        }
      }
      continue;
    }
    const auto& c = cells[static_cast<std::size_t>(cand.theta_index)];
    Hypothesis hyp{-1.0, Pose2::Zero()};
    for (int dy = 0; dy < f && cand.oy + dy <= w; ++dy) {
      for (int dx = 0; dx < f && cand.ox + dx <= w; ++dx) {
        double score = 0.0;
        for (const auto& [cx, cy] : c) score += g.At(g.fine, cx + cand.ox + dx, cy + cand.oy + dy);
        ++out.evaluated;
        if (score > hyp.score) {
          hyp.score = score;
          hyp.pose = Pose2(guess(0) + (cand.ox + dx) * g.res, guess(1) + (cand.oy + dy) * g.res,
                           WrapAngle(guess(2) + (cand.theta_index - n_theta) * theta_step));
        }
      }
    }
    blocks.push_back(hyp);
    best = std::max(best, hyp.score);
  }
  const double n = static_cast<double>(pts.size());
  std::size_t best_index = 0;
  for (std::size_t i = 1; i < blocks.size(); ++i) {
    if (blocks[i].score > blocks[best_index].score) best_index = i;
  }
  out.pose = blocks[best_index].pose;
  out.score = blocks[best_index].score / n;
  for (const Hypothesis& h : blocks) {
    const Pose2 d = Between(out.pose, h.pose);
    const bool distinct = d.head<2>().norm() > o.distinct_m || std::abs(d(2)) > o.distinct_rad;
    if (distinct && h.score / n > out.second_score) {
      out.second_score = h.score / n;
      out.second_pose = h.pose;
    }
  }
  if (out.second_score < o.second_ratio * out.score) {
    out.second_score = 0.0;
    out.second_pose = Pose2::Zero();
  }
  return out;
}

}  // namespace cslam
