// Scan matching and keyframe selection for Python: options as plain structs, results as
// read-only values, points as (N, 2) float64 arrays. Matching releases the GIL.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <tuple>
#include <utility>
#include <vector>

#include "bindings.h"
#include "cslam/keyframe_selection.h"
#include "cslam/scan_matching.h"

namespace py = pybind11;

namespace cslam::bindings {

void BindScanMatching(py::module_& m) {
  py::class_<KeyframeOptions>(m, "KeyframeOptions")
      .def(py::init<>())
      .def_readwrite("min_distance_m", &KeyframeOptions::min_distance_m)
      .def_readwrite("min_rotation_rad", &KeyframeOptions::min_rotation_rad)
      .def_readwrite("max_interval_s", &KeyframeOptions::max_interval_s)
      .def("validate", &KeyframeOptions::validate);
  py::class_<KeyframeSelector>(m, "KeyframeSelector")
      .def(py::init<const KeyframeOptions&>(), py::arg("options"))
      .def("offer", &KeyframeSelector::Offer, py::arg("pose"), py::arg("t_s"))
      .def_property_readonly("num_keyframes", &KeyframeSelector::num_keyframes);

  py::class_<NormalOptions>(m, "NormalOptions")
      .def(py::init<>())
      .def_readwrite("half_window", &NormalOptions::half_window)
      .def_readwrite("max_neighbour_m", &NormalOptions::max_neighbour_m)
      .def_readwrite("max_line_rms_m", &NormalOptions::max_line_rms_m)
      .def("validate", &NormalOptions::validate);
  py::class_<IcpOptions>(m, "IcpOptions")
      .def(py::init<>())
      .def_readwrite("max_rounds", &IcpOptions::max_rounds)
      .def_readwrite("solver_iterations", &IcpOptions::solver_iterations)
      .def_readwrite("max_correspondence_m", &IcpOptions::max_correspondence_m)
      .def_readwrite("min_correspondence_m", &IcpOptions::min_correspondence_m)
      .def_readwrite("huber_m", &IcpOptions::huber_m)
      .def_readwrite("min_sigma_m", &IcpOptions::min_sigma_m)
      .def_readwrite("inlier_m", &IcpOptions::inlier_m)
      .def_readwrite("min_correspondences", &IcpOptions::min_correspondences)
      .def_readwrite("convergence_m", &IcpOptions::convergence_m)
      .def_readwrite("convergence_rad", &IcpOptions::convergence_rad)
      .def("validate", &IcpOptions::validate);
  py::class_<CorrelativeOptions>(m, "CorrelativeOptions")
      .def(py::init<>())
      .def_readwrite("window_xy_m", &CorrelativeOptions::window_xy_m)
      .def_readwrite("window_theta_rad", &CorrelativeOptions::window_theta_rad)
      .def_readwrite("resolution_m", &CorrelativeOptions::resolution_m)
      .def_readwrite("coarse_factor", &CorrelativeOptions::coarse_factor)
      .def_readwrite("theta_step_rad", &CorrelativeOptions::theta_step_rad)
      .def_readwrite("sigma_m", &CorrelativeOptions::sigma_m)
      .def_readwrite("distinct_m", &CorrelativeOptions::distinct_m)
      .def_readwrite("distinct_rad", &CorrelativeOptions::distinct_rad)
      .def_readwrite("second_ratio", &CorrelativeOptions::second_ratio)
      .def_readwrite("max_points", &CorrelativeOptions::max_points)
      .def("validate", &CorrelativeOptions::validate);

  py::class_<ScanMatch>(m, "ScanMatch")
      .def_readonly("ok", &ScanMatch::ok)
      .def_readonly("reason", &ScanMatch::reason)
      .def_readonly("pose", &ScanMatch::pose)
      .def_readonly("information", &ScanMatch::information)
      .def_readonly("correspondences", &ScanMatch::correspondences)
      .def_readonly("inliers", &ScanMatch::inliers)
      .def_readonly("fitness", &ScanMatch::fitness)
      .def_readonly("rms_m", &ScanMatch::rms_m)
      .def_readonly("sigma_m", &ScanMatch::sigma_m)
      .def_readonly("rounds", &ScanMatch::rounds);
  py::class_<CorrelativeResult>(m, "CorrelativeResult")
      .def_readonly("pose", &CorrelativeResult::pose)
      .def_readonly("score", &CorrelativeResult::score)
      .def_readonly("second_score", &CorrelativeResult::second_score)
      .def_readonly("second_pose", &CorrelativeResult::second_pose)
      .def_readonly("evaluated", &CorrelativeResult::evaluated);

  py::class_<PointMap>(m, "PointMap")
      .def(py::init([](const Points2& points, const Points2& normals, double cell_m) {
             return PointMap(points, normals, cell_m);
           }),
           py::arg("points"), py::arg("normals"), py::arg("cell_m"))
      .def("nearest", &PointMap::Nearest, py::arg("p"), py::arg("max_distance_m"))
      .def("__len__", &PointMap::size);

  m.def(
      "scan_normals",
      [](const Points2& points, const NormalOptions& options) {
        Points2 normals;
        std::vector<std::uint8_t> valid;
        ScanNormals(points, options, &normals, &valid);
        py::array_t<bool> v(static_cast<py::ssize_t>(valid.size()));
        auto vv = v.mutable_unchecked<1>();
        for (py::ssize_t i = 0; i < vv.shape(0); ++i)
          vv(i) = valid[static_cast<std::size_t>(i)] != 0;
        return std::make_tuple(std::move(normals), std::move(v));
      },
      py::arg("points"), py::arg("options"),
      "(normals (N, 2), valid (N,)) of an ordered scan; see cpp/include/cslam/scan_matching.h.");
  m.def(
      "match_scan",
      [](const PointMap& map, const Points2& scan, const Pose2& guess, const IcpOptions& options,
         const Pose2& prior, const Matrix3& prior_information) {
        py::gil_scoped_release release;
        return MatchScan(map, scan, guess, options, prior, prior_information);
      },
      py::arg("map"), py::arg("scan"), py::arg("guess"), py::arg("options"),
      py::arg("prior") = Pose2::Zero(), py::arg("prior_information") = Matrix3::Zero(),
      "Point-to-line ICP of scan against map from guess (see scan_matching.h).");
  m.def(
      "point_to_line_residuals",
      [](const Points2& scan, const Points2& targets, const Points2& normals, const Pose2& pose) {
        Eigen::Matrix<double, Eigen::Dynamic, 3> J;
        Eigen::VectorXd r = PointToLineResiduals(scan, targets, normals, pose, &J);
        return std::make_tuple(std::move(r), std::move(J));
      },
      py::arg("scan"), py::arg("targets"), py::arg("normals"), py::arg("pose"),
      "(r (N,), J (N, 3)) point-to-line residuals and right-perturbation Jacobians.");
  m.def(
      "correlative_search",
      [](const Points2& map_points, const Points2& scan, const Pose2& guess,
         const CorrelativeOptions& options) {
        py::gil_scoped_release release;
        return CorrelativeSearch(map_points, scan, guess, options);
      },
      py::arg("map_points"), py::arg("scan"), py::arg("guess"), py::arg("options"),
      "Exhaustive branch-and-bound search of scan over a window around guess.");
}

}  // namespace cslam::bindings
