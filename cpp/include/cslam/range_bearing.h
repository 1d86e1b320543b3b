// Measurement and motion models of the EKF-SLAM filter, with their Jacobians J_out_in
// (docs/algorithms.md, "The boat motion model" and "Measurement models"). Every pointer
// argument is optional (nullptr skips it); each Jacobian is checked against central finite
// differences in range_bearing_test.cc.
#pragma once

#include <Eigen/Core>

#include "cslam/se2.h"

namespace cslam {

using Vector2 = Eigen::Vector2d;
using Matrix22 = Eigen::Matrix2d;

// z = (rho, beta): rho = |m - t|, beta = wrap(atan2(m_y - y, m_x - x) - psi), for the pose
// p = (x, y, psi) and the point m, both in the map frame. Undefined (the Jacobians divide by
// rho) when m coincides with t.
Vector2 RangeBearing(const Pose2& pose, const Point2& m, Matrix23* J_z_pose = nullptr,
                     Matrix22* J_z_m = nullptr);

// The inverse model used to initialize a feature: m = t + rho (cos(psi + beta), sin(psi + beta)).
Point2 InverseRangeBearing(const Pose2& pose, const Vector2& z, Matrix23* J_m_pose = nullptr,
                           Matrix22* J_m_z = nullptr);

// Body-frame velocity and yaw-rate input held constant over one prediction step.
struct MotionInput {
  double u_mps = 0.0;     // surge (forward) velocity, body frame
  double v_mps = 0.0;     // sway (port, +y) velocity, body frame
  double r_radps = 0.0;   // yaw rate, counter-clockwise positive
  double scale_uv = 1.0;  // multiplicative scale on (u, v) (odometry calibration state)
  double scale_r = 1.0;   // multiplicative scale on r (odometry calibration state)
};

// One prediction step of the surface-craft kinematics over dt_s, midpoint rule in heading:
//   psi_m = psi + s_r r dt / 2
//   x  += s_uv (u cos psi_m - v sin psi_m) dt
//   y  += s_uv (u sin psi_m + v cos psi_m) dt
//   psi = wrap(psi + s_r r dt)
// The midpoint heading makes the step second-order accurate (the Euler step beside it in
// docs/algorithms.md, "The boat motion model", is its first-order truncation) at the same
// cost, which matters when inputs arrive at 1-10 Hz while the boat turns. J_out_pose is 3x3;
// J_out_input is 3x3 with respect to (u, v, r); J_out_scale is 3x2 with respect to (scale_uv,
// scale_r).
Pose2 PredictPose(const Pose2& pose, const MotionInput& input, double dt_s,
                  Matrix3* J_out_pose = nullptr, Matrix3* J_out_input = nullptr,
                  Eigen::Matrix<double, 3, 2>* J_out_scale = nullptr);

// GPS antenna position in the map frame: g = t + R(psi) a for the body-frame lever arm a.
Point2 GpsPosition(const Pose2& pose, const Point2& antenna_body_m, Matrix23* J_g_pose = nullptr);

}  // namespace cslam
