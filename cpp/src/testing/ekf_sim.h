// A small deterministic simulator for the EKF-SLAM tests: a vehicle driven by noisy
// body-frame velocity and yaw-rate inputs among point landmarks, observed by a range-bearing
// sensor. The truth follows the filter's own discrete motion model with the true inputs,
// and the filter receives inputs with white noise of the configured densities (per-step
// standard deviation sigma / sqrt(dt)), so a correct filter is exactly consistent up to
// linearization.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "cslam/range_bearing.h"
#include "cslam/se2.h"

namespace cslam::testing {

// Portable normal deviates: std::normal_distribution is implementation-defined, and the
// tests must draw the same numbers on every standard library.
class Gaussian {
 public:
  explicit Gaussian(uint64_t seed) : engine_(seed) {}
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double operator()() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u1 = Uniform();
    while (u1 <= 0.0) u1 = Uniform();
    const double u2 = Uniform();
    const double r = std::sqrt(-2.0 * std::log(u1));
    spare_ = r * std::sin(2.0 * M_PI * u2);
    has_spare_ = true;
    return r * std::cos(2.0 * M_PI * u2);
  }

 private:
  std::mt19937_64 engine_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

inline double Nees(const Eigen::VectorXd& error, const Eigen::MatrixXd& P) {
  return error.dot(P.ldlt().solve(error));
}

// Landmarks on a jittered ring, at least `min_spacing_m` apart.
inline std::vector<Point2> RingLandmarks(int count, double radius_m, double jitter_m,
                                         uint64_t seed) {
  Gaussian g(seed);
  std::vector<Point2> out;
  for (int k = 0; k < count; ++k) {
    const double a = 2.0 * M_PI * k / count;
    out.emplace_back(radius_m * std::cos(a) + jitter_m * g(),
                     radius_m * std::sin(a) + jitter_m * g());
  }
  return out;
}

}  // namespace cslam::testing
