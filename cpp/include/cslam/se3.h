// SE(3) geometry for pose graphs of underwater vehicles, in GTSAM's conventions so that graph
// errors compare directly (docs/algorithms.md, "Pose graphs").
//
// A pose T = (R, t) maps points of its frame into the parent frame: p_parent = R p + t.
// The tangent vector is xi = (v, omega): translation part first, then rotation, the order of
// g2o's information matrices. GTSAM orders the same numbers (omega, v); only the order
// differs. Exp and Log are the exact group maps (not a Cayley or first-order retraction), as
// GTSAM's Pose3 Expmap/Logmap. Right perturbations: T (+) delta = T * Exp(delta).
//
// Jacobians are named J_out_in and checked against finite differences in se3_test.cc.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace cslam {

using Matrix6 = Eigen::Matrix<double, 6, 6>;
using Vector6 = Eigen::Matrix<double, 6, 1>;
using Tangent3 = Vector6;  // (v_x, v_y, v_z, omega_x, omega_y, omega_z)

struct Pose3 {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // unit quaternion R
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();         // t, metres

  Pose3() = default;
  Pose3(const Eigen::Quaterniond& q, const Eigen::Vector3d& t) : rotation(q), translation(t) {}
};

// [w]x, the matrix of the cross product w x (.).
Eigen::Matrix3d Skew(const Eigen::Vector3d& w);

// SO(3) exponential (Rodrigues, series near zero) and logarithm (from the quaternion, which
// stays accurate near 0 and pi); the logarithm's angle is in [0, pi].
Eigen::Quaterniond ExpSo3(const Eigen::Vector3d& omega);
Eigen::Vector3d LogSo3(const Eigen::Quaterniond& q);

// Right Jacobian of SO(3) and its inverse: Exp(w + d) ~= Exp(w) Exp(Jr(w) d).
Eigen::Matrix3d RightJacobianSo3(const Eigen::Vector3d& omega);
Eigen::Matrix3d RightJacobianInverseSo3(const Eigen::Vector3d& omega);

// a * b, a^-1, a^-1 * b.
Pose3 Compose(const Pose3& a, const Pose3& b);
Pose3 Inverse(const Pose3& a);
Pose3 Between(const Pose3& a, const Pose3& b);

// Exp(v, omega) = (Exp(omega), V(omega) v), V = I + (1-cos th)/th^2 W + (th-sin th)/th^3 W^2.
Pose3 Exp(const Tangent3& xi);
// Log(R, t) = (V(omega)^-1 t, Log(R)), GTSAM's Pose3::Logmap with its halves swapped.
Tangent3 Log(const Pose3& pose);

// Adjoint Ad_T = [R, [t]x R; 0, R] in (v, omega) order: T Exp(xi) T^-1 = Exp(Ad_T xi).
Matrix6 Adjoint(const Pose3& pose);

// Inverse right Jacobian of SE(3): Log(T Exp(d)) ~= Log(T) + Jr^-1(Log(T)) d
// (Barfoot, State Estimation for Robotics, 2017, §7.1.5, with the Q block).
Matrix6 RightJacobianInverse(const Tangent3& xi);

}  // namespace cslam
