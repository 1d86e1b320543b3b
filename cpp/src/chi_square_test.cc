#include "cslam/chi_square.h"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

namespace cslam {
namespace {

// Reference quantiles from the standard tables (Abramowitz & Stegun Table 26.8 and
// NIST/SEMATECH e-Handbook 1.3.6.7.4), printed to the digits they give.
TEST(ChiSquare, QuantilesMatchPublishedTables) {
  EXPECT_NEAR(ChiSquareQuantile(0.95, 1), 3.841458820694124, 1e-9);
  EXPECT_NEAR(ChiSquareQuantile(0.95, 2), 5.991464547107979, 1e-9);
  EXPECT_NEAR(ChiSquareQuantile(0.95, 3), 7.814727903251178, 1e-9);
  EXPECT_NEAR(ChiSquareQuantile(0.99, 2), 9.210340371976184, 1e-9);
  EXPECT_NEAR(ChiSquareQuantile(0.975, 10), 20.483, 5e-4);
  EXPECT_NEAR(ChiSquareQuantile(0.025, 10), 3.247, 5e-4);
  EXPECT_NEAR(ChiSquareQuantile(0.99, 100), 135.807, 5e-4);
  EXPECT_NEAR(ChiSquareQuantile(0.01, 100), 70.065, 5e-4);
}

// The 1-dof quantile is the square of the normal quantile: chi2_1(p) = z((1+p)/2)^2, and
// the normal CDF is exact through erf, so CDF(quantile) must return p.
TEST(ChiSquare, OneDofAgreesWithErf) {
  for (double x : {0.01, 0.5, 1.0, 3.0, 10.0, 30.0}) {
    EXPECT_NEAR(ChiSquareCdf(x, 1), std::erf(std::sqrt(x / 2.0)), 1e-13) << x;
  }
}

TEST(ChiSquare, QuantileInvertsCdfAcrossDofAndTails) {
  for (int dof : {1, 2, 3, 4, 5, 7, 10, 20, 50, 150, 400}) {
    for (double p : {1e-6, 0.001, 0.025, 0.05, 0.5, 0.9, 0.95, 0.975, 0.99, 0.9999, 1 - 1e-9}) {
      const double x = ChiSquareQuantile(p, dof);
      EXPECT_NEAR(ChiSquareCdf(x, dof), p, 1e-10 * std::max(1.0, 1.0 / (1.0 - p)) + 1e-12)
          << "dof " << dof << " p " << p;
    }
  }
}

TEST(ChiSquare, CdfOfEvenDofHasClosedForm) {
  // dof = 4: CDF = 1 - exp(-x/2) (1 + x/2).
  for (double x : {0.1, 1.0, 4.0, 9.0, 40.0}) {
    EXPECT_NEAR(ChiSquareCdf(x, 4), 1.0 - std::exp(-x / 2) * (1 + x / 2), 1e-14);
  }
}

TEST(ChiSquare, RejectsMisuse) {
  EXPECT_THROW(ChiSquareQuantile(0.0, 2), std::invalid_argument);
  EXPECT_THROW(ChiSquareQuantile(1.0, 2), std::invalid_argument);
  EXPECT_THROW(ChiSquareQuantile(0.5, 0), std::invalid_argument);
  EXPECT_THROW(ChiSquareCdf(1.0, 0), std::invalid_argument);
  EXPECT_EQ(ChiSquareCdf(-1.0, 3), 0.0);
}

}  // namespace
}  // namespace cslam
