// SE(2) geometry in the project's notation (docs/algorithms.md, "Notation and SE(2)").
//
// A pose is the vector p = (x, y, psi): the position of a frame's origin and its yaw
// (counter-clockwise, radians) in the parent frame. `a (+) b` is composition,
// `(-) a` the inverse, `a (+) m` maps a point m from frame a into a's parent.
//
// Jacobians are those of the coordinate maps on (x, y, psi) vectors, named J_out_in
// (manif's convention for names). They are what an EKF on (x, y, psi) needs; each is
// checked against central finite differences in se2_test.cc. Every pointer argument is
// optional: pass nullptr to skip that Jacobian. Results are angle-wrapped to (-pi, pi].
#pragma once

#include <Eigen/Core>

namespace cslam {

using Pose2 = Eigen::Vector3d;     // (x_m, y_m, psi_rad)
using Tangent2 = Eigen::Vector3d;  // (v_x, v_y, omega): se(2) coordinates
using Point2 = Eigen::Vector2d;
using Matrix3 = Eigen::Matrix3d;
using Matrix23 = Eigen::Matrix<double, 2, 3>;
using Matrix2 = Eigen::Matrix2d;

// Wraps an angle to (-pi, pi]. Finite input required; NaN propagates.
double WrapAngle(double angle_rad);

// Rotation matrix R(psi) = [cos -sin; sin cos].
Matrix2 Rotation(double psi_rad);

// out = a (+) b = (t_a + R(psi_a) t_b, psi_a + psi_b).
Pose2 Compose(const Pose2& a, const Pose2& b, Matrix3* J_out_a = nullptr,
              Matrix3* J_out_b = nullptr);

// a (+) b for independent uncertain poses, with the first-order covariance of the result
// J_a P_a J_a^T + J_b P_b J_b^T (symmetrized) in *P_out: a sub-map's origin composed with the
// vehicle's pose in it.
Pose2 ComposeWithCovariance(const Pose2& a, const Matrix3& P_a, const Pose2& b, const Matrix3& P_b,
                            Matrix3* P_out);

// out = (-) a = (-R(psi_a)^T t_a, -psi_a).
Pose2 Inverse(const Pose2& a, Matrix3* J_out_a = nullptr);

// out = (-) a (+) b: pose b expressed in frame a, = (R(psi_a)^T (t_b - t_a), psi_b - psi_a).
Pose2 Between(const Pose2& a, const Pose2& b, Matrix3* J_out_a = nullptr,
              Matrix3* J_out_b = nullptr);

// out = a (+) m = t_a + R(psi_a) m: point m in frame a mapped into a's parent frame.
Point2 TransformPoint(const Pose2& a, const Point2& m, Matrix23* J_out_a = nullptr,
                      Matrix2* J_out_m = nullptr);

// out = (-) a (+) p = R(psi_a)^T (p - t_a): point p of a's parent expressed in frame a.
Point2 InverseTransformPoint(const Pose2& a, const Point2& p, Matrix23* J_out_a = nullptr,
                             Matrix2* J_out_p = nullptr);

// Exponential map se(2) -> SE(2): (V(omega) v, omega) with
// V = [sin(w)/w, -(1-cos(w))/w; (1-cos(w))/w, sin(w)/w] (Sola et al. 2018, Eq. 156).
// Taylor-expanded near omega = 0.
Pose2 Exp(const Tangent2& tau, Matrix3* J_out_tau = nullptr);

// Adjoint in (v_x, v_y, omega) order: a (+) Exp(tau) (+) (-) a = Exp(Adjoint(a) tau), i.e.
// [R(psi_a), (y_a, -x_a)^T; 0 0 1]. It moves a perturbation from a's frame to its parent's.
Matrix3 Adjoint(const Pose2& a);

// Logarithmic map SE(2) -> se(2), the inverse of Exp for psi in (-pi, pi]:
// (V(psi)^-1 t, psi). J_out_p is the inverse of Exp's Jacobian at the result.
Tangent2 Log(const Pose2& p, Matrix3* J_out_p = nullptr);

}  // namespace cslam
