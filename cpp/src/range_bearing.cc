#include "cslam/range_bearing.h"

#include <cmath>

namespace cslam {

Vector2 RangeBearing(const Pose2& pose, const Point2& m, Matrix23* J_z_pose, Matrix22* J_z_m) {
  const double dx = m.x() - pose.x();
  const double dy = m.y() - pose.y();
  const double q = dx * dx + dy * dy;
  const double rho = std::sqrt(q);
  const Vector2 z(rho, WrapAngle(std::atan2(dy, dx) - pose.z()));
  if (J_z_m != nullptr || J_z_pose != nullptr) {
    // d rho / d m = (dx, dy) / rho; d beta / d m = (-dy, dx) / q; pose terms are the negatives,
    // plus d beta / d psi = -1.
    Matrix22 J_m;
    J_m << dx / rho, dy / rho, -dy / q, dx / q;
    if (J_z_m != nullptr) *J_z_m = J_m;
    if (J_z_pose != nullptr) {
      J_z_pose->leftCols<2>() = -J_m;
      J_z_pose->col(2) = Vector2(0.0, -1.0);
    }
  }
  return z;
}

Point2 InverseRangeBearing(const Pose2& pose, const Vector2& z, Matrix23* J_m_pose,
                           Matrix22* J_m_z) {
  const double a = pose.z() + z.y();
  const double c = std::cos(a);
  const double s = std::sin(a);
  const Point2 m(pose.x() + z.x() * c, pose.y() + z.x() * s);
  if (J_m_pose != nullptr) {
    *J_m_pose << 1.0, 0.0, -z.x() * s, 0.0, 1.0, z.x() * c;
  }
  if (J_m_z != nullptr) {
    *J_m_z << c, -z.x() * s, s, z.x() * c;
  }
  return m;
}

Pose2 PredictPose(const Pose2& pose, const MotionInput& in, double dt_s, Matrix3* J_out_pose,
                  Matrix3* J_out_input, Eigen::Matrix<double, 3, 2>* J_out_scale) {
  const double r_eff = in.scale_r * in.r_radps;
  const double psi_m = pose.z() + 0.5 * r_eff * dt_s;
  const double c = std::cos(psi_m);
  const double s = std::sin(psi_m);
  const double k = in.scale_uv;
  // World-frame velocity before scaling, and its derivative with respect to psi_m.
  const double vx = in.u_mps * c - in.v_mps * s;
  const double vy = in.u_mps * s + in.v_mps * c;
  const double dvx_dpsi = -vy;
  const double dvy_dpsi = vx;
  const Pose2 out(pose.x() + k * vx * dt_s, pose.y() + k * vy * dt_s,
                  WrapAngle(pose.z() + r_eff * dt_s));
  if (J_out_pose != nullptr) {
    *J_out_pose << 1.0, 0.0, k * dvx_dpsi * dt_s, 0.0, 1.0, k * dvy_dpsi * dt_s, 0.0, 0.0, 1.0;
  }
  // psi_m depends on r through 0.5 s_r dt, and on s_r through 0.5 r dt.
  if (J_out_input != nullptr) {
    const double dpsim_dr = 0.5 * in.scale_r * dt_s;
    *J_out_input << k * c * dt_s, -k * s * dt_s, k * dvx_dpsi * dpsim_dr * dt_s,  //
        k * s * dt_s, k * c * dt_s, k * dvy_dpsi * dpsim_dr * dt_s,               //
        0.0, 0.0, in.scale_r * dt_s;
  }
  if (J_out_scale != nullptr) {
    const double dpsim_dsr = 0.5 * in.r_radps * dt_s;
    *J_out_scale << vx * dt_s, k * dvx_dpsi * dpsim_dsr * dt_s,  //
        vy * dt_s, k * dvy_dpsi * dpsim_dsr * dt_s,              //
        0.0, in.r_radps * dt_s;
  }
  return out;
}

Point2 GpsPosition(const Pose2& pose, const Point2& a, Matrix23* J_g_pose) {
  const double c = std::cos(pose.z());
  const double s = std::sin(pose.z());
  const Point2 g(pose.x() + c * a.x() - s * a.y(), pose.y() + s * a.x() + c * a.y());
  if (J_g_pose != nullptr) {
    *J_g_pose << 1.0, 0.0, -s * a.x() - c * a.y(), 0.0, 1.0, c * a.x() - s * a.y();
  }
  return g;
}

}  // namespace cslam
