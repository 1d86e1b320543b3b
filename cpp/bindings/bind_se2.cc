// SE(2) for Python: each function takes poses as length-3 arrays (x, y, psi) and points as
// length-2 arrays, and the *_jacobians variants return (value, J_out_in...) tuples. The
// batch variants take (N, 3) / (N, 2) arrays and loop in C++.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <stdexcept>
#include <tuple>

#include "bindings.h"
#include "cslam/se2.h"

namespace py = pybind11;

namespace cslam::bindings {
namespace {

using PoseRows = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using PointRows = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

void RequireSameRows(Eigen::Index a, Eigen::Index b, const char* what) {
  if (a != b && a != 1 && b != 1) {
    throw std::invalid_argument(std::string(what) + ": row counts differ (" + std::to_string(a) +
                                " vs " + std::to_string(b) + ") and neither is 1");
  }
}

}  // namespace

void BindSe2(py::module_& m) {
  m.def("se2_wrap_angle", &WrapAngle, py::arg("angle_rad"));
  m.def(
      "se2_wrap_angles",
      [](const Eigen::Ref<const Eigen::VectorXd>& a) {
        Eigen::VectorXd out(a.size());
        for (Eigen::Index i = 0; i < a.size(); ++i) out(i) = WrapAngle(a(i));
        return out;
      },
      py::arg("angles_rad"));

  m.def(
      "se2_compose",
      [](const Pose2& a, const Pose2& b) {
        Matrix3 J_a, J_b;
        const Pose2 out = Compose(a, b, &J_a, &J_b);
        return std::make_tuple(out, J_a, J_b);
      },
      py::arg("a"), py::arg("b"), "(a (+) b, J_out_a, J_out_b)");
  m.def(
      "se2_compose_covariance",
      [](const Pose2& a, const Matrix3& P_a, const Pose2& b, const Matrix3& P_b) {
        Matrix3 P;
        const Pose2 out = ComposeWithCovariance(a, P_a, b, P_b, &P);
        return std::make_tuple(out, P);
      },
      py::arg("a"), py::arg("P_a"), py::arg("b"), py::arg("P_b"),
      "(a (+) b, its covariance J_a P_a J_a^T + J_b P_b J_b^T) for independent a, b");
  m.def(
      "se2_inverse",
      [](const Pose2& a) {
        Matrix3 J;
        const Pose2 out = Inverse(a, &J);
        return std::make_tuple(out, J);
      },
      py::arg("a"), "((-) a, J_out_a)");
  m.def(
      "se2_between",
      [](const Pose2& a, const Pose2& b) {
        Matrix3 J_a, J_b;
        const Pose2 out = Between(a, b, &J_a, &J_b);
        return std::make_tuple(out, J_a, J_b);
      },
      py::arg("a"), py::arg("b"), "((-) a (+) b, J_out_a, J_out_b)");
  m.def(
      "se2_transform_point",
      [](const Pose2& a, const Point2& p) {
        Matrix23 J_a;
        Matrix2 J_p;
        const Point2 out = TransformPoint(a, p, &J_a, &J_p);
        return std::make_tuple(out, J_a, J_p);
      },
      py::arg("a"), py::arg("point"), "(a (+) point, J_out_a, J_out_point)");
  m.def(
      "se2_inverse_transform_point",
      [](const Pose2& a, const Point2& p) {
        Matrix23 J_a;
        Matrix2 J_p;
        const Point2 out = InverseTransformPoint(a, p, &J_a, &J_p);
        return std::make_tuple(out, J_a, J_p);
      },
      py::arg("a"), py::arg("point"), "((-) a (+) point, J_out_a, J_out_point)");
  m.def(
      "se2_exp",
      [](const Tangent2& tau) {
        Matrix3 J;
        const Pose2 out = Exp(tau, &J);
        return std::make_tuple(out, J);
      },
      py::arg("tau"), "(Exp(tau), J_out_tau)");
  m.def(
      "se2_log",
      [](const Pose2& p) {
        Matrix3 J;
        const Tangent2 out = Log(p, &J);
        return std::make_tuple(out, J);
      },
      py::arg("pose"), "(Log(pose), J_out_pose)");

  m.def(
      "se2_compose_batch",
      [](const Eigen::Ref<const PoseRows>& a, const Eigen::Ref<const PoseRows>& b) {
        RequireSameRows(a.rows(), b.rows(), "se2_compose_batch");
        const Eigen::Index n = std::max(a.rows(), b.rows());
        PoseRows out(n, 3);
        for (Eigen::Index i = 0; i < n; ++i) {
          out.row(i) = Compose(a.row(a.rows() == 1 ? 0 : i).transpose(),
                               b.row(b.rows() == 1 ? 0 : i).transpose())
                           .transpose();
        }
        return out;
      },
      py::arg("a"), py::arg("b"));
  m.def(
      "se2_between_batch",
      [](const Eigen::Ref<const PoseRows>& a, const Eigen::Ref<const PoseRows>& b) {
        RequireSameRows(a.rows(), b.rows(), "se2_between_batch");
        const Eigen::Index n = std::max(a.rows(), b.rows());
        PoseRows out(n, 3);
        for (Eigen::Index i = 0; i < n; ++i) {
          out.row(i) = Between(a.row(a.rows() == 1 ? 0 : i).transpose(),
                               b.row(b.rows() == 1 ? 0 : i).transpose())
                           .transpose();
        }
        return out;
      },
      py::arg("a"), py::arg("b"));
  m.def(
      "se2_exp_batch",
      [](const Eigen::Ref<const PoseRows>& tau) {
        PoseRows out(tau.rows(), 3);
        for (Eigen::Index i = 0; i < tau.rows(); ++i) out.row(i) = Exp(tau.row(i).transpose());
        return out;
      },
      py::arg("tau"));
  m.def(
      "se2_log_batch",
      [](const Eigen::Ref<const PoseRows>& poses) {
        PoseRows out(poses.rows(), 3);
        for (Eigen::Index i = 0; i < poses.rows(); ++i) out.row(i) = Log(poses.row(i).transpose());
        return out;
      },
      py::arg("poses"));
  m.def(
      "se2_transform_points",
      [](const Pose2& a, const Eigen::Ref<const PointRows>& points) {
        PointRows out(points.rows(), 2);
        for (Eigen::Index i = 0; i < points.rows(); ++i) {
          out.row(i) = TransformPoint(a, points.row(i).transpose()).transpose();
        }
        return out;
      },
      py::arg("a"), py::arg("points"));
}

}  // namespace cslam::bindings
