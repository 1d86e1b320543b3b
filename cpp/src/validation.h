// Argument checks shared by the core. Misuse throws std::invalid_argument with a message
// that names the argument: the core never prints or aborts, and a caller (the Python layer
// turns these into ValueError) can tell which input was bad.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <string>

namespace cslam {

// Throws std::invalid_argument(what) unless ok.
void Require(bool ok, const std::string& what);

// Throws "<name> must be finite and > 0, got <v>" unless Positive(v).
void RequirePositive(double v, const std::string& name);

inline bool Positive(double v) { return std::isfinite(v) && v > 0.0; }

// What a physical input can be, generously (no boat, car or robot comes near). Beyond these a
// value is a corrupt stream or a bug, and feeding it on would overflow the covariance to inf
// within a few prediction steps, or integrate for centuries (one step per 0.1 s).
inline constexpr double kMaxSpeedMps = 1e3;
inline constexpr double kMaxYawRateRadps = 1e3;
inline constexpr double kMaxRangeM = 1e6;
inline constexpr double kMaxPositionM = 1e8;  // from the map origin: farther than the antipode
inline constexpr int64_t kMaxTimeSpanNs = 86400LL * 1000000000LL;  // one day between events

// Whether to_ns is at most kMaxTimeSpanNs after from_ns (true when before it), without
// overflowing for any pair of int64 times.
inline bool WithinTimeSpan(int64_t from_ns, int64_t to_ns) {
  return to_ns <= from_ns || static_cast<uint64_t>(to_ns) - static_cast<uint64_t>(from_ns) <=
                                 static_cast<uint64_t>(kMaxTimeSpanNs);
}
inline bool NonNegative(double v) { return std::isfinite(v) && v >= 0.0; }
inline bool Probability(double p) { return std::isfinite(p) && p > 0.0 && p < 1.0; }

// How much of positive definiteness RequireCovariance proves beyond finite and symmetric.
enum class Definiteness {
  // Variances >= 0 only (O(n^2)). For matrices that arrive quantized (sub-maps and origins
  // sent over the link round each entry once), where a rounding-level negative eigenvalue
  // of a near-singular covariance must not refuse the data.
  kNonNegativeDiagonal,
  kSemidefinite,  // LDLT pivots >= 0 (up to rounding): a filter's own state covariance
  kDefinite,      // LDLT pivots > 0: a covariance that is inverted (measurement noise)
};

// Requires C finite, symmetric and as definite as asked; the message is `what` followed by
// the property that failed (": must be finite", ": must be symmetric", ...). Symmetry and
// the semidefinite pivots allow rounding relative to 1 + max |C_ij|.
void RequireCovariance(const Eigen::MatrixXd& C, const std::string& what,
                       Definiteness definiteness);

// A 2x2 symmetric positive definite test by hand, for checks at sensor rate (per
// observation), where the general check's LDLT would allocate.
bool SymmetricPositiveDefinite2(const Eigen::Matrix2d& C);

}  // namespace cslam
