#include "cslam/se3.h"

#include <cmath>

namespace cslam {
namespace {

// (1-cos th)/th^2 and (th-sin th)/th^3, series below 1e-4 where the closed forms cancel.
void SoCoefficients(double theta, double* a, double* b) {
  if (theta < 1e-4) {
    const double t2 = theta * theta;
    *a = 0.5 - t2 / 24.0;
    *b = 1.0 / 6.0 - t2 / 120.0;
  } else {
    const double t2 = theta * theta;
    *a = (1.0 - std::cos(theta)) / t2;
    *b = (theta - std::sin(theta)) / (t2 * theta);
  }
}

// 1/th^2 - (1+cos th)/(2 th sin th): the W^2 coefficient of the inverse SO(3) Jacobians.
double InverseCoefficient(double theta) {
  if (theta < 1e-4) return 1.0 / 12.0 + theta * theta / 720.0;
  return 1.0 / (theta * theta) - (1.0 + std::cos(theta)) / (2.0 * theta * std::sin(theta));
}

// Barfoot's Q(rho, phi): the upper-right block of the left Jacobian of SE(3).
Eigen::Matrix3d QBlock(const Eigen::Vector3d& rho, const Eigen::Vector3d& phi) {
  const double theta = phi.norm();
  double c1, c2, c3;
  if (theta < 2e-2) {
    // Series: the closed forms lose ~eps/theta^4 to cancellation.
    const double t2 = theta * theta;
    c1 = 1.0 / 6.0 - t2 / 120.0;
    c2 = 1.0 / 24.0 - t2 / 720.0;
    c3 = 1.0 / 120.0 - t2 / 2520.0;
  } else {
    const double s = std::sin(theta);
    const double c = std::cos(theta);
    const double t2 = theta * theta;
    c1 = (theta - s) / (t2 * theta);
    c2 = (t2 + 2.0 * c - 2.0) / (2.0 * t2 * t2);
    c3 = (2.0 * theta - 3.0 * s + theta * c) / (2.0 * t2 * t2 * theta);
  }
  const Eigen::Matrix3d P = Skew(phi);
  const Eigen::Matrix3d R = Skew(rho);
  const Eigen::Matrix3d PR = P * R;
  const Eigen::Matrix3d RP = R * P;
  const Eigen::Matrix3d PRP = PR * P;
  return 0.5 * R + c1 * (PR + RP + PRP) + c2 * (P * PR + RP * P - 3.0 * PRP) +
         c3 * (PRP * P + P * PRP);
}

}  // namespace

Eigen::Matrix3d Skew(const Eigen::Vector3d& w) {
  Eigen::Matrix3d m;
  m << 0.0, -w.z(), w.y(),  //
      w.z(), 0.0, -w.x(),   //
      -w.y(), w.x(), 0.0;
  return m;
}

Eigen::Quaterniond ExpSo3(const Eigen::Vector3d& omega) {
  const double theta = omega.norm();
  const double half = 0.5 * theta;
  // sin(th/2)/th, series below 1e-6 (error th^4/3840).
  const double k = theta < 1e-6 ? 0.5 - theta * theta / 48.0 : std::sin(half) / theta;
  Eigen::Quaterniond q(std::cos(half), k * omega.x(), k * omega.y(), k * omega.z());
  return q;
}

Eigen::Vector3d LogSo3(const Eigen::Quaterniond& q_in) {
  // q and -q are the same rotation: take w >= 0 so that the angle is in [0, pi].
  Eigen::Quaterniond q = q_in;
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();
  const Eigen::Vector3d v = q.vec();
  const double n = v.norm();
  // 2 atan2(n, w) / n, series below 1e-8 (error n^2 / w^3 relative).
  const double k = n < 1e-8 ? 2.0 / q.w() : 2.0 * std::atan2(n, q.w()) / n;
  return k * v;
}

Eigen::Matrix3d RightJacobianSo3(const Eigen::Vector3d& omega) {
  double a, b;
  SoCoefficients(omega.norm(), &a, &b);
  const Eigen::Matrix3d W = Skew(omega);
  return Eigen::Matrix3d::Identity() - a * W + b * W * W;
}

Eigen::Matrix3d RightJacobianInverseSo3(const Eigen::Vector3d& omega) {
  const Eigen::Matrix3d W = Skew(omega);
  return Eigen::Matrix3d::Identity() + 0.5 * W + InverseCoefficient(omega.norm()) * W * W;
}

Pose3 Compose(const Pose3& a, const Pose3& b) {
  return Pose3(a.rotation * b.rotation, a.translation + a.rotation * b.translation);
}

Pose3 Inverse(const Pose3& a) {
  const Eigen::Quaterniond qi = a.rotation.conjugate();
  return Pose3(qi, -(qi * a.translation));
}

Pose3 Between(const Pose3& a, const Pose3& b) {
  const Eigen::Quaterniond qi = a.rotation.conjugate();
  return Pose3(qi * b.rotation, qi * (b.translation - a.translation));
}

Pose3 Exp(const Tangent3& xi) {
  const Eigen::Vector3d v = xi.head<3>();
  const Eigen::Vector3d w = xi.tail<3>();
  double a, b;
  SoCoefficients(w.norm(), &a, &b);
  const Eigen::Matrix3d W = Skew(w);
  const Eigen::Matrix3d V = Eigen::Matrix3d::Identity() + a * W + b * W * W;
  return Pose3(ExpSo3(w), V * v);
}

Tangent3 Log(const Pose3& pose) {
  const Eigen::Vector3d w = LogSo3(pose.rotation);
  const Eigen::Matrix3d W = Skew(w);
  const Eigen::Matrix3d V_inv =
      Eigen::Matrix3d::Identity() - 0.5 * W + InverseCoefficient(w.norm()) * W * W;
  Tangent3 xi;
  xi.head<3>() = V_inv * pose.translation;
  xi.tail<3>() = w;
  return xi;
}

Matrix6 Adjoint(const Pose3& pose) {
  const Eigen::Matrix3d R = pose.rotation.toRotationMatrix();
  Matrix6 ad;
  ad.topLeftCorner<3, 3>() = R;
  ad.topRightCorner<3, 3>() = Skew(pose.translation) * R;
  ad.bottomLeftCorner<3, 3>().setZero();
  ad.bottomRightCorner<3, 3>() = R;
  return ad;
}

Matrix6 RightJacobianInverse(const Tangent3& xi) {
  // Jr(xi) = Jl(-xi) = [Jr_so3(w), Q(-v, -w); 0, Jr_so3(w)]; invert the block triangle.
  const Eigen::Vector3d v = xi.head<3>();
  const Eigen::Vector3d w = xi.tail<3>();
  const Eigen::Matrix3d J_inv = RightJacobianInverseSo3(w);
  const Eigen::Matrix3d Q = QBlock(-v, -w);
  Matrix6 out;
  out.topLeftCorner<3, 3>() = J_inv;
  out.topRightCorner<3, 3>() = -J_inv * Q * J_inv;
  out.bottomLeftCorner<3, 3>().setZero();
  out.bottomRightCorner<3, 3>() = J_inv;
  return out;
}

}  // namespace cslam
