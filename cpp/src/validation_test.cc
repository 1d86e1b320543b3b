#include "validation.h"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>

namespace cslam {
namespace {

// The message RequireCovariance throws for C, or "" when it accepts C.
std::string Refusal(const Eigen::MatrixXd& C, Definiteness d) {
  try {
    RequireCovariance(C, "C", d);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(RequireCovariance, NamesThePropertyThatFailed) {
  Eigen::Matrix2d nan = Eigen::Matrix2d::Identity();
  nan(0, 1) = std::numeric_limits<double>::quiet_NaN();
  Eigen::Matrix2d asymmetric = Eigen::Matrix2d::Identity();
  asymmetric(0, 1) = 1e-6;
  for (Definiteness d :
       {Definiteness::kNonNegativeDiagonal, Definiteness::kSemidefinite, Definiteness::kDefinite}) {
    EXPECT_EQ(Refusal(nan, d), "C: must be finite");
    EXPECT_EQ(Refusal(asymmetric, d), "C: must be symmetric");
    EXPECT_EQ(Refusal(Eigen::Matrix2d::Identity(), d), "");
  }
  // Rounding-level asymmetry relative to the entries is accepted.
  Eigen::Matrix2d rounded = 1e3 * Eigen::Matrix2d::Identity();
  rounded(0, 1) = 1e-8;
  EXPECT_EQ(Refusal(rounded, Definiteness::kDefinite), "");
}

TEST(RequireCovariance, EachLevelProvesWhatItSays) {
  // Non-negative variances but a negative eigenvalue (-1): only the diagonal test passes it.
  Eigen::Matrix2d indefinite;
  indefinite << 1.0, 2.0, 2.0, 1.0;
  EXPECT_EQ(Refusal(indefinite, Definiteness::kNonNegativeDiagonal), "");
  EXPECT_EQ(Refusal(indefinite, Definiteness::kSemidefinite), "C: must be positive semi-definite");
  EXPECT_EQ(Refusal(indefinite, Definiteness::kDefinite), "C: must be positive definite");
  // Singular PSD: semi-definite, not definite.
  Eigen::Matrix2d singular;
  singular << 1.0, 1.0, 1.0, 1.0;
  EXPECT_EQ(Refusal(singular, Definiteness::kSemidefinite), "");
  EXPECT_EQ(Refusal(singular, Definiteness::kDefinite), "C: must be positive definite");
  EXPECT_EQ(Refusal(Eigen::Matrix3d::Zero(), Definiteness::kSemidefinite), "");
  Eigen::Matrix2d negative = Eigen::Matrix2d::Identity();
  negative(1, 1) = -1e-3;
  EXPECT_EQ(Refusal(negative, Definiteness::kNonNegativeDiagonal),
            "C: must have non-negative variances");
}

TEST(SymmetricPositiveDefinite2, AcceptsOnlySymmetricPositiveDefinite) {
  Eigen::Matrix2d C;
  C << 2.0, 0.5, 0.5, 1.0;
  EXPECT_TRUE(SymmetricPositiveDefinite2(C));
  C(0, 1) = 0.6;
  EXPECT_FALSE(SymmetricPositiveDefinite2(C));
  C << 1.0, 2.0, 2.0, 1.0;
  EXPECT_FALSE(SymmetricPositiveDefinite2(C));
  C << -1.0, 0.0, 0.0, -1.0;  // determinant > 0, still not positive
  EXPECT_FALSE(SymmetricPositiveDefinite2(C));
}

TEST(Require, PredicatesRejectNonFinite) {
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(Positive(1e-300));
  EXPECT_FALSE(Positive(0.0) || Positive(inf) || Positive(nan));
  EXPECT_TRUE(NonNegative(0.0));
  EXPECT_FALSE(NonNegative(-1e-300) || NonNegative(inf) || NonNegative(nan));
  EXPECT_TRUE(Probability(0.5));
  EXPECT_FALSE(Probability(0.0) || Probability(1.0) || Probability(nan));
  EXPECT_THROW(Require(false, "x"), std::invalid_argument);
  EXPECT_NO_THROW(Require(true, "x"));
}

TEST(Require, TimeSpansDoNotOverflow) {
  const int64_t lo = std::numeric_limits<int64_t>::min();
  const int64_t hi = std::numeric_limits<int64_t>::max();
  EXPECT_TRUE(WithinTimeSpan(0, kMaxTimeSpanNs));
  EXPECT_FALSE(WithinTimeSpan(0, kMaxTimeSpanNs + 1));
  EXPECT_FALSE(WithinTimeSpan(0, hi));
  EXPECT_FALSE(WithinTimeSpan(lo, hi));  // the difference does not fit int64
  EXPECT_TRUE(WithinTimeSpan(hi, lo));   // backwards: not a span forward
  EXPECT_TRUE(WithinTimeSpan(hi - 5, hi));
}

}  // namespace
}  // namespace cslam
