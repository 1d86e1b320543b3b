#include "cslam/chi_square.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace cslam {
namespace {

// Regularized lower incomplete gamma P(a, x) for a > 0, x >= 0.
double RegularizedGammaP(double a, double x) {
  if (x <= 0.0) return 0.0;
  const double log_prefix = a * std::log(x) - x - std::lgamma(a);
  if (x < a + 1.0) {
    // Series: P = x^a e^-x / Gamma(a+1) * sum_n x^n / ((a+1)...(a+n)).
    double term = 1.0 / a;
    double sum = term;
    for (int n = 1; n < 1000; ++n) {
      term *= x / (a + n);
      sum += term;
      if (std::abs(term) < std::abs(sum) * 1e-16) break;
    }
    return std::exp(log_prefix) * sum;
  }
  // Continued fraction for Q = 1 - P, modified Lentz's method.
  constexpr double kTiny = 1e-300;
  double b = x + 1.0 - a;
  double c = 1.0 / kTiny;
  double d = 1.0 / b;
  double h = d;
  for (int i = 1; i < 1000; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < kTiny) d = kTiny;
    c = b + an / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    const double delta = d * c;
    h *= delta;
    if (std::abs(delta - 1.0) < 1e-16) break;
  }
  return 1.0 - std::exp(log_prefix) * h;
}

}  // namespace

double ChiSquareCdf(double x, int dof) {
  if (dof < 1)
    throw std::invalid_argument("ChiSquareCdf: dof must be >= 1, got " + std::to_string(dof));
  if (!std::isfinite(x)) throw std::invalid_argument("ChiSquareCdf: x must be finite");
  if (x <= 0.0) return 0.0;
  return RegularizedGammaP(0.5 * dof, 0.5 * x);
}

double ChiSquareQuantile(double probability, int dof) {
  if (dof < 1) {
    throw std::invalid_argument("ChiSquareQuantile: dof must be >= 1, got " + std::to_string(dof));
  }
  if (!(probability > 0.0 && probability < 1.0)) {
    throw std::invalid_argument("ChiSquareQuantile: probability must lie in (0, 1), got " +
                                std::to_string(probability));
  }
  if (dof == 2) return -2.0 * std::log1p(-probability);  // exact: CDF = 1 - exp(-x/2)
  // Bracket [lo, hi] with CDF(lo) < p <= CDF(hi), then Newton steps kept inside it.
  double lo = 0.0;
  double hi = dof + 10.0 * std::sqrt(2.0 * dof) + 10.0;
  while (ChiSquareCdf(hi, dof) < probability) hi *= 2.0;
  // Wilson-Hilferty start: chi2 ~ k (1 - 2/(9k) + z sqrt(2/(9k)))^3, z from a rough normal
  // quantile; it only needs to land inside the bracket.
  const double t = std::sqrt(-2.0 * std::log(probability < 0.5 ? probability : 1.0 - probability));
  double z = t - (2.515517 + 0.802853 * t + 0.010328 * t * t) /
                     (1.0 + 1.432788 * t + 0.189269 * t * t + 0.001308 * t * t * t);
  if (probability < 0.5) z = -z;
  const double k = dof;
  double x = k * std::pow(1.0 - 2.0 / (9.0 * k) + z * std::sqrt(2.0 / (9.0 * k)), 3.0);
  if (!(x > lo && x < hi)) x = 0.5 * (lo + hi);
  const double half_k = 0.5 * k;
  const double log_norm = half_k * std::log(2.0) + std::lgamma(half_k);
  for (int iter = 0; iter < 200; ++iter) {
    const double f = ChiSquareCdf(x, dof) - probability;
    if (f < 0.0) {
      lo = x;
    } else {
      hi = x;
    }
    const double pdf = std::exp((half_k - 1.0) * std::log(x) - 0.5 * x - log_norm);
    double next = (pdf > 0.0) ? x - f / pdf : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    if (std::abs(next - x) <= 1e-14 * std::max(1.0, x)) return next;
    x = next;
    if (hi - lo <= 1e-14 * std::max(1.0, x)) return x;
  }
  return x;
}

}  // namespace cslam
