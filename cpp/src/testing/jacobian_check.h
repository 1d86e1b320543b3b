// Central finite differences for checking analytic Jacobians in the C++ tests.
//
// NumericJacobian(f, x) returns d f / d x at x, column by column, with step h. Angle
// outputs are differenced through WrapAngle when `wrap_rows` marks them, so a Jacobian
// taken near psi = pi is not spoiled by the jump of the wrapped value.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <vector>

#include "cslam/se2.h"

namespace cslam::testing {

inline Eigen::MatrixXd NumericJacobian(
    const std::function<Eigen::VectorXd(const Eigen::VectorXd&)>& f, const Eigen::VectorXd& x,
    const std::vector<int>& wrap_rows = {}, double h = 1e-6) {
  const Eigen::VectorXd f0 = f(x);
  Eigen::MatrixXd J(f0.size(), x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    Eigen::VectorXd xp = x;
    Eigen::VectorXd xm = x;
    xp(i) += h;
    xm(i) -= h;
    Eigen::VectorXd d = f(xp) - f(xm);
    for (int row : wrap_rows) d(row) = WrapAngle(d(row));
    J.col(i) = d / (2.0 * h);
  }
  return J;
}

}  // namespace cslam::testing
