// Chi-square distribution: CDF and quantile (inverse CDF), computed rather than tabulated so
// that every gate in the filters follows from a probability and a degree-of-freedom count.
//
// The CDF is the regularized lower incomplete gamma function P(k/2, x/2), evaluated by its
// power series below a + 1 and by the Lentz continued fraction of Q above (the split that
// keeps both convergent in few terms; Abramowitz & Stegun 6.5.29 and 6.5.31). The quantile
// inverts the CDF by safeguarded Newton iteration on a bracket, to ~1e-12 relative accuracy.
#pragma once

namespace cslam {

// P(X <= x) for X ~ chi-square with `dof` degrees of freedom (dof >= 1). x <= 0 gives 0.
// Throws std::invalid_argument for dof < 1 or non-finite x.
double ChiSquareCdf(double x, int dof);

// The x with ChiSquareCdf(x, dof) = probability, for probability in (0, 1) and dof >= 1.
// Throws std::invalid_argument otherwise.
double ChiSquareQuantile(double probability, int dof);

}  // namespace cslam
