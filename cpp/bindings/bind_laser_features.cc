// Laser features for Python: options as a plain struct, the summary as read-only values.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <tuple>
#include <utility>

#include "bindings.h"
#include "cslam/laser_features.h"

namespace py = pybind11;

namespace cslam::bindings {

void BindLaserFeatures(py::module_& m) {
  py::class_<LaserFeatureOptions>(m, "LaserFeatureOptions")
      .def(py::init<>())
      .def_readwrite("min_range_m", &LaserFeatureOptions::min_range_m)
      .def_readwrite("max_range_m", &LaserFeatureOptions::max_range_m)
      .def_readwrite("range_sigma_m", &LaserFeatureOptions::range_sigma_m)
      .def_readwrite("bearing_sigma_rad", &LaserFeatureOptions::bearing_sigma_rad)
      .def_readwrite("breakpoint_incidence_rad", &LaserFeatureOptions::breakpoint_incidence_rad)
      .def_readwrite("max_missing_beams", &LaserFeatureOptions::max_missing_beams)
      .def_readwrite("min_cluster_points", &LaserFeatureOptions::min_cluster_points)
      .def_readwrite("max_point_extent_m", &LaserFeatureOptions::max_point_extent_m)
      .def_readwrite("flat_point_tolerance_m", &LaserFeatureOptions::flat_point_tolerance_m)
      .def_readwrite("circle_correction", &LaserFeatureOptions::circle_correction)
      .def_readwrite("point_shape_sigma_fraction", &LaserFeatureOptions::point_shape_sigma_fraction)
      .def_readwrite("line_split_distance_m", &LaserFeatureOptions::line_split_distance_m)
      .def_readwrite("min_line_points", &LaserFeatureOptions::min_line_points)
      .def_readwrite("min_line_length_m", &LaserFeatureOptions::min_line_length_m)
      .def_readwrite("min_corner_angle_rad", &LaserFeatureOptions::min_corner_angle_rad)
      .def_readwrite("max_corner_gap_m", &LaserFeatureOptions::max_corner_gap_m)
      .def("validate", &LaserFeatureOptions::Validate);

  py::class_<LaserFeature>(m, "LaserFeature")
      .def_property_readonly(
          "is_corner", [](const LaserFeature& f) { return f.kind == LaserFeatureKind::kCorner; })
      .def_readonly("position_m", &LaserFeature::position_m)
      .def_readonly("range_m", &LaserFeature::range_m)
      .def_readonly("bearing_rad", &LaserFeature::bearing_rad)
      .def_readonly("covariance_range_bearing", &LaserFeature::covariance_range_bearing)
      .def_readonly("covariance_xy", &LaserFeature::covariance_xy)
      .def_readonly("radius_m", &LaserFeature::radius_m)
      .def_readonly("corner_angle_rad", &LaserFeature::corner_angle_rad)
      .def_readonly("first_beam", &LaserFeature::first_beam)
      .def_readonly("last_beam", &LaserFeature::last_beam);

  py::class_<LaserLine>(m, "LaserLine")
      .def_readonly("alpha_rad", &LaserLine::alpha_rad)
      .def_readonly("d_m", &LaserLine::d_m)
      .def_readonly("covariance_alpha_d", &LaserLine::covariance_alpha_d)
      .def_readonly("start_m", &LaserLine::start_m)
      .def_readonly("end_m", &LaserLine::end_m)
      .def_readonly("rms_residual_m", &LaserLine::rms_residual_m)
      .def_readonly("first_beam", &LaserLine::first_beam)
      .def_readonly("last_beam", &LaserLine::last_beam)
      .def_readonly("cluster", &LaserLine::cluster);

  py::class_<LaserCluster>(m, "LaserCluster")
      .def_readonly("first_beam", &LaserCluster::first_beam)
      .def_readonly("last_beam", &LaserCluster::last_beam)
      .def_readonly("num_points", &LaserCluster::num_points);

  py::class_<LaserFeatureSummary>(m, "LaserFeatureSummary")
      .def_readonly("features", &LaserFeatureSummary::features)
      .def_readonly("lines", &LaserFeatureSummary::lines)
      .def_readonly("clusters", &LaserFeatureSummary::clusters)
      .def_readonly("num_valid_returns", &LaserFeatureSummary::num_valid_returns)
      .def_readonly("num_discarded_clusters", &LaserFeatureSummary::num_discarded_clusters);

  m.def(
      "extract_laser_features",
      [](const Eigen::Ref<const Eigen::VectorXd>& ranges_m,
         const Eigen::Ref<const Eigen::VectorXd>& angles_rad, const LaserFeatureOptions& options) {
        py::gil_scoped_release release;
        return ExtractLaserFeatures(ranges_m, angles_rad, options);
      },
      py::arg("ranges_m"), py::arg("angles_rad"), py::arg("options"),
      "Point and corner features of one 2D scan (see cpp/include/cslam/laser_features.h).");
  m.def(
      "extract_laser_observations",
      [](const Eigen::Ref<const Eigen::VectorXd>& ranges_m,
         const Eigen::Ref<const Eigen::VectorXd>& angles_rad, const LaserFeatureOptions& options,
         const Pose2& sensor_in_body) {
        RangeBearingObservations obs;
        {
          py::gil_scoped_release release;
          obs = FeaturesAsRangeBearing(ExtractLaserFeatures(ranges_m, angles_rad, options).features,
                                       sensor_in_body);
        }
        const auto n = static_cast<py::ssize_t>(obs.covariance.size());
        py::array_t<double> cov({n, py::ssize_t{2}, py::ssize_t{2}});
        auto c = cov.mutable_unchecked<3>();
        for (py::ssize_t k = 0; k < n; ++k) {
          const Matrix2& C = obs.covariance[static_cast<size_t>(k)];
          c(k, 0, 0) = C(0, 0);
          c(k, 0, 1) = C(0, 1);
          c(k, 1, 0) = C(1, 0);
          c(k, 1, 1) = C(1, 1);
        }
        return std::make_tuple(std::move(obs.z), std::move(cov));
      },
      py::arg("ranges_m"), py::arg("angles_rad"), py::arg("options"), py::arg("sensor_in_body"),
      "The features of one scan as range-bearing observations from the body origin: (z (N, 2) "
      "rows range_m, bearing_rad; covariance (N, 2, 2)). See FeaturesAsRangeBearing.");
}

}  // namespace cslam::bindings
