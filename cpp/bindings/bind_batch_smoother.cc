// The batch smoother for Python: variables and factors cross as float64 arrays, one row per
// item, so a whole dataset is added in a few calls. Optimize releases the GIL.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <stdexcept>
#include <string>

#include "bindings.h"
#include "cslam/batch_smoother.h"

namespace py = pybind11;

namespace cslam::bindings {
namespace {

using RowsX = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using IndexVector = Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1>;

void RequireShape(const Eigen::Ref<const RowsX>& m, Eigen::Index rows, Eigen::Index cols,
                  const char* what) {
  if (m.rows() != rows || m.cols() != cols) {
    throw std::invalid_argument(std::string(what) + " must be (" + std::to_string(rows) + ", " +
                                std::to_string(cols) + "), got (" + std::to_string(m.rows()) +
                                ", " + std::to_string(m.cols()) + ")");
  }
}

std::size_t Index(std::int64_t i, const char* what) {
  if (i < 0) throw std::invalid_argument(std::string(what) + " index must be >= 0");
  return static_cast<std::size_t>(i);
}

template <int N>
Eigen::Matrix<double, N, N> Square(const Eigen::Ref<const RowsX>& m, Eigen::Index row) {
  Eigen::Matrix<double, N, N> out;
  for (int r = 0; r < N; ++r) {
    for (int c = 0; c < N; ++c) out(r, c) = m(row, r * N + c);
  }
  return out;
}

// Range-bearing factors of one kind from arrays: observer and target indices, z (K, 2),
// information (K, 4) flattened row-major.
template <class Add>
void AddObservations(const Eigen::Ref<const IndexVector>& observer,
                     const Eigen::Ref<const IndexVector>& target, const Eigen::Ref<const RowsX>& z,
                     const Eigen::Ref<const RowsX>& information, int kernel, double width,
                     Add add) {
  const Eigen::Index n = observer.size();
  if (target.size() != n) throw std::invalid_argument("observer and target lengths differ");
  RequireShape(z, n, 2, "z");
  RequireShape(information, n, 4, "information");
  if (kernel < 0 || kernel > 3) throw std::invalid_argument("kernel must be 0..3");
  const RobustLoss loss{static_cast<RobustKernel>(kernel), width};
  for (Eigen::Index i = 0; i < n; ++i) {
    add(Index(observer(i), "observer"), Index(target(i), "target"), Eigen::Vector2d(z.row(i)),
        Square<2>(information, i), loss);
  }
}

}  // namespace

void BindBatchSmoother(py::module_& m) {
  py::class_<SmootherOptions>(m, "SmootherOptions")
      .def(py::init<>())
      .def_readwrite("max_iterations", &SmootherOptions::max_iterations)
      .def_readwrite("function_tolerance", &SmootherOptions::function_tolerance)
      .def_readwrite("gradient_tolerance", &SmootherOptions::gradient_tolerance)
      .def_readwrite("parameter_tolerance", &SmootherOptions::parameter_tolerance)
      .def_readwrite("max_solve_seconds", &SmootherOptions::max_solve_seconds)
      .def_readwrite("initial_trust_region_radius", &SmootherOptions::initial_trust_region_radius)
      .def_readwrite("num_threads", &SmootherOptions::num_threads)
      .def_readwrite("initialization_window_s", &SmootherOptions::initialization_window_s)
      .def_readwrite("initialization_iterations", &SmootherOptions::initialization_iterations)
      .def("validate", &SmootherOptions::validate);
  py::class_<SmootherSummary>(m, "SmootherSummary")
      .def_readonly("initial_cost", &SmootherSummary::initial_cost)
      .def_readonly("final_cost", &SmootherSummary::final_cost)
      .def_readonly("iterations", &SmootherSummary::iterations)
      .def_readonly("successful_iterations", &SmootherSummary::successful_iterations)
      .def_property_readonly(
          "termination", [](const SmootherSummary& s) { return TerminationName(s.termination); })
      .def_readonly("message", &SmootherSummary::message)
      .def_readonly("solve_seconds", &SmootherSummary::solve_seconds);
  py::class_<BatchSmoother>(m, "BatchSmoother")
      .def(py::init<>())
      .def(
          "add_poses",
          [](BatchSmoother& s, const Eigen::Ref<const RowsX>& poses,
             const Eigen::Ref<const Eigen::VectorXd>& stamps) {
            RequireShape(poses, poses.rows(), 3, "poses");
            if (stamps.size() != poses.rows()) {
              throw std::invalid_argument("stamps must have one entry per pose");
            }
            const std::size_t first = s.num_poses();
            for (Eigen::Index i = 0; i < poses.rows(); ++i) {
              s.AddPose(Pose2(poses(i, 0), poses(i, 1), poses(i, 2)), stamps(i));
            }
            return first;
          },
          py::arg("poses"), py::arg("stamps"),
          "adds (N, 3) poses with their stamps [s]; returns the index of the first")
      .def(
          "add_landmarks",
          [](BatchSmoother& s, const Eigen::Ref<const RowsX>& points) {
            RequireShape(points, points.rows(), 2, "points");
            const std::size_t first = s.num_landmarks();
            for (Eigen::Index i = 0; i < points.rows(); ++i) {
              s.AddLandmark(Point2(points(i, 0), points(i, 1)));
            }
            return first;
          },
          py::arg("points"), "adds (M, 2) landmarks; returns the index of the first")
      .def(
          "add_pose_prior",
          [](BatchSmoother& s, std::int64_t pose, const Eigen::Vector3d& mean,
             const Eigen::Matrix3d& information) {
            s.AddPosePrior(Index(pose, "pose"), mean, information);
          },
          py::arg("pose"), py::arg("mean"), py::arg("information"))
      .def(
          "add_odometry",
          [](BatchSmoother& s, const Eigen::Ref<const IndexVector>& from,
             const Eigen::Ref<const IndexVector>& to, const Eigen::Ref<const RowsX>& deltas,
             const Eigen::Ref<const RowsX>& information) {
            const Eigen::Index n = from.size();
            if (to.size() != n) throw std::invalid_argument("from and to lengths differ");
            RequireShape(deltas, n, 3, "deltas");
            RequireShape(information, n, 9, "information");
            for (Eigen::Index i = 0; i < n; ++i) {
              s.AddOdometry(Index(from(i), "from"), Index(to(i), "to"),
                            Pose2(deltas(i, 0), deltas(i, 1), deltas(i, 2)),
                            Square<3>(information, i));
            }
          },
          py::arg("from_poses"), py::arg("to_poses"), py::arg("deltas"), py::arg("information"))
      .def(
          "add_landmark_observations",
          [](BatchSmoother& s, const Eigen::Ref<const IndexVector>& pose,
             const Eigen::Ref<const IndexVector>& landmark, const Eigen::Ref<const RowsX>& z,
             const Eigen::Ref<const RowsX>& information, int kernel, double width) {
            AddObservations(pose, landmark, z, information, kernel, width,
                            [&](std::size_t a, std::size_t b, const Eigen::Vector2d& zi,
                                const Eigen::Matrix2d& info, const RobustLoss& loss) {
                              s.AddLandmarkObservation(a, b, zi, info, loss);
                            });
          },
          py::arg("poses"), py::arg("landmarks"), py::arg("z"), py::arg("information"),
          py::arg("kernel"), py::arg("width"))
      .def(
          "add_pose_observations",
          [](BatchSmoother& s, const Eigen::Ref<const IndexVector>& observer,
             const Eigen::Ref<const IndexVector>& target, const Eigen::Ref<const RowsX>& z,
             const Eigen::Ref<const RowsX>& information, int kernel, double width) {
            AddObservations(observer, target, z, information, kernel, width,
                            [&](std::size_t a, std::size_t b, const Eigen::Vector2d& zi,
                                const Eigen::Matrix2d& info, const RobustLoss& loss) {
                              s.AddPoseObservation(a, b, zi, info, loss);
                            });
          },
          py::arg("observers"), py::arg("targets"), py::arg("z"), py::arg("information"),
          py::arg("kernel"), py::arg("width"))
      .def("num_poses", &BatchSmoother::num_poses)
      .def("num_landmarks", &BatchSmoother::num_landmarks)
      .def("num_observations", &BatchSmoother::num_observations)
      .def("poses",
           [](const BatchSmoother& s) {
             RowsX out(static_cast<Eigen::Index>(s.num_poses()), 3);
             for (std::size_t i = 0; i < s.num_poses(); ++i) {
               out.row(static_cast<Eigen::Index>(i)) = s.GetPose(i).transpose();
             }
             return out;
           })
      .def("landmarks",
           [](const BatchSmoother& s) {
             RowsX out(static_cast<Eigen::Index>(s.num_landmarks()), 2);
             for (std::size_t i = 0; i < s.num_landmarks(); ++i) {
               out.row(static_cast<Eigen::Index>(i)) = s.GetLandmark(i).transpose();
             }
             return out;
           })
      .def("observation_chi2", &BatchSmoother::ObservationChi2)
      .def("optimize", &BatchSmoother::Optimize, py::arg("options"),
           py::call_guard<py::gil_scoped_release>());
  m.def(
      "smoother_range_bearing_residual",
      [](const Eigen::Vector2d& z, const Eigen::Vector3d& pose, const Eigen::Vector2d& point) {
        Matrix23 J_x;
        Matrix2 J_p;
        const Eigen::Vector2d r = BatchSmoother::RangeBearingResidual(z, pose, point, &J_x, &J_p);
        return py::make_tuple(r, Eigen::MatrixXd(J_x), Eigen::MatrixXd(J_p));
      },
      py::arg("z"), py::arg("pose"), py::arg("point"),
      "(r, J_r_pose (right perturbation), J_r_point)");
}

}  // namespace cslam::bindings
