#include "cslam/se2.h"

#include <Eigen/LU>
#include <cmath>

namespace cslam {
namespace {

constexpr double kPi = 3.14159265358979323846;

// sin(w)/w, (1-cos(w))/w and their derivatives; series below |w| = 1e-4, where the
// closed forms lose about half their digits to cancellation.
struct ExpCoefficients {
  double a;     // sin(w)/w
  double b;     // (1-cos(w))/w
  double da_w;  // d a / d w
  double db_w;  // d b / d w
};

ExpCoefficients Coefficients(double w) {
  ExpCoefficients c{};
  if (std::abs(w) < 1e-4) {
    const double w2 = w * w;
    c.a = 1.0 - w2 / 6.0;
    c.b = w / 2.0 - w * w2 / 24.0;
    c.da_w = -w / 3.0;
    c.db_w = 0.5 - w2 / 8.0;
  } else {
    const double s = std::sin(w);
    const double co = std::cos(w);
    c.a = s / w;
    c.b = (1.0 - co) / w;
    c.da_w = (w * co - s) / (w * w);
    c.db_w = (w * s - (1.0 - co)) / (w * w);
  }
  return c;
}

}  // namespace

double WrapAngle(double angle_rad) {
  if (angle_rad > -kPi && angle_rad <= kPi) return angle_rad;
  double wrapped = std::fmod(angle_rad + kPi, 2.0 * kPi);
  if (wrapped <= 0.0) wrapped += 2.0 * kPi;
  return wrapped - kPi;
}

Matrix2 Rotation(double psi_rad) {
  const double c = std::cos(psi_rad);
  const double s = std::sin(psi_rad);
  Matrix2 r;
  r << c, -s, s, c;
  return r;
}

Pose2 Compose(const Pose2& a, const Pose2& b, Matrix3* J_out_a, Matrix3* J_out_b) {
  const double c = std::cos(a.z());
  const double s = std::sin(a.z());
  const Pose2 out(a.x() + c * b.x() - s * b.y(), a.y() + s * b.x() + c * b.y(),
                  WrapAngle(a.z() + b.z()));
  if (J_out_a != nullptr) {
    *J_out_a << 1.0, 0.0, -s * b.x() - c * b.y(),  //
        0.0, 1.0, c * b.x() - s * b.y(),           //
        0.0, 0.0, 1.0;
  }
  if (J_out_b != nullptr) {
    *J_out_b << c, -s, 0.0,  //
        s, c, 0.0,           //
        0.0, 0.0, 1.0;
  }
  return out;
}

Pose2 ComposeWithCovariance(const Pose2& a, const Matrix3& P_a, const Pose2& b, const Matrix3& P_b,
                            Matrix3* P_out) {
  Matrix3 J_a, J_b;
  const Pose2 out = Compose(a, b, &J_a, &J_b);
  if (P_out != nullptr) {
    const Matrix3 P = J_a * P_a * J_a.transpose() + J_b * P_b * J_b.transpose();
    *P_out = 0.5 * (P + P.transpose());
  }
  return out;
}

Pose2 Inverse(const Pose2& a, Matrix3* J_out_a) {
  const double c = std::cos(a.z());
  const double s = std::sin(a.z());
  const Pose2 out(-c * a.x() - s * a.y(), s * a.x() - c * a.y(), WrapAngle(-a.z()));
  if (J_out_a != nullptr) {
    *J_out_a << -c, -s, s * a.x() - c * a.y(),  //
        s, -c, c * a.x() + s * a.y(),           //
        0.0, 0.0, -1.0;
  }
  return out;
}

Pose2 Between(const Pose2& a, const Pose2& b, Matrix3* J_out_a, Matrix3* J_out_b) {
  const double c = std::cos(a.z());
  const double s = std::sin(a.z());
  const double dx = b.x() - a.x();
  const double dy = b.y() - a.y();
  const Pose2 out(c * dx + s * dy, -s * dx + c * dy, WrapAngle(b.z() - a.z()));
  if (J_out_a != nullptr) {
    *J_out_a << -c, -s, -s * dx + c * dy,  //
        s, -c, -c * dx - s * dy,           //
        0.0, 0.0, -1.0;
  }
  if (J_out_b != nullptr) {
    *J_out_b << c, s, 0.0,  //
        -s, c, 0.0,         //
        0.0, 0.0, 1.0;
  }
  return out;
}

Point2 TransformPoint(const Pose2& a, const Point2& m, Matrix23* J_out_a, Matrix2* J_out_m) {
  const double c = std::cos(a.z());
  const double s = std::sin(a.z());
  const Point2 out(a.x() + c * m.x() - s * m.y(), a.y() + s * m.x() + c * m.y());
  if (J_out_a != nullptr) {
    *J_out_a << 1.0, 0.0, -s * m.x() - c * m.y(),  //
        0.0, 1.0, c * m.x() - s * m.y();
  }
  if (J_out_m != nullptr) {
    *J_out_m << c, -s, s, c;
  }
  return out;
}

Point2 InverseTransformPoint(const Pose2& a, const Point2& p, Matrix23* J_out_a, Matrix2* J_out_p) {
  const double c = std::cos(a.z());
  const double s = std::sin(a.z());
  const double dx = p.x() - a.x();
  const double dy = p.y() - a.y();
  const Point2 out(c * dx + s * dy, -s * dx + c * dy);
  if (J_out_a != nullptr) {
    *J_out_a << -c, -s, -s * dx + c * dy,  //
        s, -c, -c * dx - s * dy;
  }
  if (J_out_p != nullptr) {
    *J_out_p << c, s, -s, c;
  }
  return out;
}

Matrix3 Adjoint(const Pose2& a) {
  const double c = std::cos(a.z());
  const double s = std::sin(a.z());
  Matrix3 ad;
  ad << c, -s, a.y(),  //
      s, c, -a.x(),    //
      0.0, 0.0, 1.0;
  return ad;
}

Pose2 Exp(const Tangent2& tau, Matrix3* J_out_tau) {
  const ExpCoefficients k = Coefficients(tau.z());
  const double vx = tau.x();
  const double vy = tau.y();
  const Pose2 out(k.a * vx - k.b * vy, k.b * vx + k.a * vy, WrapAngle(tau.z()));
  if (J_out_tau != nullptr) {
    *J_out_tau << k.a, -k.b, k.da_w * vx - k.db_w * vy,  //
        k.b, k.a, k.db_w * vx + k.da_w * vy,             //
        0.0, 0.0, 1.0;
  }
  return out;
}

Tangent2 Log(const Pose2& p, Matrix3* J_out_p) {
  const double w = WrapAngle(p.z());
  const ExpCoefficients k = Coefficients(w);
  const double det = k.a * k.a + k.b * k.b;
  const Tangent2 out((k.a * p.x() + k.b * p.y()) / det, (-k.b * p.x() + k.a * p.y()) / det, w);
  if (J_out_p != nullptr) {
    Matrix3 J_exp;
    Exp(out, &J_exp);
    *J_out_p = J_exp.inverse();
  }
  return out;
}

}  // namespace cslam
