// EKF-SLAM for Python (wrapped by python/cslam_hil/core/ekf.py). Thin: conversion only.
// Observations are (N, 2) float64 row-major arrays, per-row covariances (N, 2, 2); Run takes the
// event columns as arrays and releases the GIL while the whole list is processed in C++.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <chrono>
#include <cstring>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include "bindings.h"
#include "cslam/chi_square.h"
#include "cslam/ekf_slam.h"

namespace py = pybind11;

namespace cslam::bindings {
namespace {

using Rows2 = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

template <typename T>
py::array_t<T> ToArray(const std::vector<T>& v, std::vector<py::ssize_t> shape) {
  py::array_t<T> a(shape);
  if (!v.empty()) std::memcpy(a.mutable_data(), v.data(), v.size() * sizeof(T));
  return a;
}

std::map<std::string, int64_t> CountsDict(const UpdateCounts& c) {
  return {{"accepted", c.accepted},   {"initialized", c.initialized}, {"gated", c.gated},
          {"ambiguous", c.ambiguous}, {"non_finite", c.non_finite},   {"singular", c.singular}};
}

// UpdateResult as a plain tuple (accepted, nis, reason, feature_id or None): the typed
// wrapper builds its dataclass from it, and a tuple is the cheapest object to hand over at
// sensor rate.
using ResultTupleT = std::tuple<bool, double, const char*, std::optional<int64_t>>;

ResultTupleT ResultTuple(const UpdateResult& r) {
  return {r.accepted, r.nis, ReasonName(r.reason),
          r.feature_id < 0 ? std::nullopt : std::optional<int64_t>(r.feature_id)};
}

std::vector<ResultTupleT> ResultList(const std::vector<UpdateResult>& rs) {
  std::vector<ResultTupleT> out;
  out.reserve(rs.size());
  for (const UpdateResult& r : rs) out.push_back(ResultTuple(r));
  return out;
}

// (N, 2, 2) float64 -> one Matrix2 per observation. The count is checked by the core, whose
// message names the expected number.
std::vector<Matrix2> Covariances(
    const py::array_t<double, py::array::c_style | py::array::forcecast>& c) {
  if (c.ndim() != 3 || c.shape(1) != 2 || c.shape(2) != 2)
    throw std::invalid_argument("covariances must have shape (N, 2, 2)");
  auto r = c.unchecked<3>();
  std::vector<Matrix2> out(static_cast<size_t>(c.shape(0)));
  for (py::ssize_t k = 0; k < c.shape(0); ++k)
    out[k] << r(k, 0, 0), r(k, 0, 1), r(k, 1, 0), r(k, 1, 1);
  return out;
}

}  // namespace

void BindEkfSlam(py::module_& m) {
  m.def("chi_square_cdf", &ChiSquareCdf, py::arg("x"), py::arg("dof"));
  m.def("chi_square_quantile", &ChiSquareQuantile, py::arg("probability"), py::arg("dof"));

  py::class_<EkfSlamOptions>(m, "EkfSlamOptions")
      .def(py::init<>())
      .def_readwrite("velocity_u_noise_density", &EkfSlamOptions::velocity_u_noise_density)
      .def_readwrite("velocity_v_noise_density", &EkfSlamOptions::velocity_v_noise_density)
      .def_readwrite("yaw_rate_noise_density", &EkfSlamOptions::yaw_rate_noise_density)
      .def_readwrite("dropout_velocity_noise_density",
                     &EkfSlamOptions::dropout_velocity_noise_density)
      .def_readwrite("dropout_yaw_rate_noise_density",
                     &EkfSlamOptions::dropout_yaw_rate_noise_density)
      .def_readwrite("input_timeout_s", &EkfSlamOptions::input_timeout_s)
      .def_readwrite("max_prediction_step_s", &EkfSlamOptions::max_prediction_step_s)
      .def_readwrite("input_delay_ns", &EkfSlamOptions::input_delay_ns)
      .def_readwrite("range_sigma_m", &EkfSlamOptions::range_sigma_m)
      .def_readwrite("bearing_sigma_rad", &EkfSlamOptions::bearing_sigma_rad)
      .def_property(
          "association", [](const EkfSlamOptions& o) { return static_cast<int>(o.association); },
          [](EkfSlamOptions& o, int v) { o.association = static_cast<Association>(v); })
      .def_readwrite("individual_gate_probability", &EkfSlamOptions::individual_gate_probability)
      .def_readwrite("joint_gate_probability", &EkfSlamOptions::joint_gate_probability)
      .def_readwrite("new_feature_gate_probability", &EkfSlamOptions::new_feature_gate_probability)
      .def_readwrite("gps_heading_gate_probability", &EkfSlamOptions::gps_heading_gate_probability)
      .def_readwrite("gps_antenna_x_m", &EkfSlamOptions::gps_antenna_x_m)
      .def_readwrite("gps_antenna_y_m", &EkfSlamOptions::gps_antenna_y_m)
      .def_readwrite("promote_after_observations", &EkfSlamOptions::promote_after_observations)
      .def_readwrite("delete_after_misses", &EkfSlamOptions::delete_after_misses)
      .def_readwrite("delete_confirmed_after_misses",
                     &EkfSlamOptions::delete_confirmed_after_misses)
      .def_readwrite("min_range_m", &EkfSlamOptions::min_range_m)
      .def_readwrite("max_range_m", &EkfSlamOptions::max_range_m)
      .def_readwrite("field_of_view_rad", &EkfSlamOptions::field_of_view_rad)
      .def_readwrite("jcbb_max_nodes", &EkfSlamOptions::jcbb_max_nodes)
      .def_readwrite("estimate_odometry_scale", &EkfSlamOptions::estimate_odometry_scale)
      .def_readwrite("odometry_scale_initial_sigma", &EkfSlamOptions::odometry_scale_initial_sigma)
      .def_readwrite("odometry_scale_random_walk", &EkfSlamOptions::odometry_scale_random_walk)
      .def("validate", &EkfSlamOptions::Validate);

  py::class_<EkfSlam>(m, "EkfSlam")
      .def(py::init<const EkfSlamOptions&, const Pose2&, const Matrix3&, int64_t>(),
           py::arg("options"), py::arg("pose"), py::arg("pose_covariance"), py::arg("time_ns") = 0)
      .def("predict", &EkfSlam::Predict, py::arg("dt_s"), py::arg("velocity_body_mps"),
           py::arg("yaw_rate_radps"))
      .def("set_velocity", &EkfSlam::SetVelocity, py::arg("t_ns"), py::arg("u_mps"),
           py::arg("v_mps"), py::arg("valid") = true)
      .def("set_yaw_rate", &EkfSlam::SetYawRate, py::arg("t_ns"), py::arg("r_radps"),
           py::arg("valid") = true)
      .def("advance_to", &EkfSlam::AdvanceTo, py::arg("t_ns"))
      .def(
          "update_gps",
          [](EkfSlam& self, const Point2& z, const Matrix2& c) {
            return ResultTuple(self.UpdateGps(z, c));
          },
          py::arg("position_enu_m"), py::arg("covariance_m2"))
      .def(
          "update_heading",
          [](EkfSlam& self, double psi, double var) {
            return ResultTuple(self.UpdateHeading(psi, var));
          },
          py::arg("psi_rad"), py::arg("variance_rad2"))
      .def(
          "update_range_bearing",
          [](EkfSlam& self, const Eigen::Ref<const Rows2>& z,
             const std::optional<std::vector<int64_t>>& ids, const Matrix2& covariance) {
            return ResultList(self.UpdateRangeBearing(z, ids ? &*ids : nullptr, covariance));
          },
          py::arg("observations"), py::arg("ids"), py::arg("covariance"))
      .def(
          "update_range_bearing_per_row",
          [](EkfSlam& self, const Eigen::Ref<const Rows2>& z,
             const std::optional<std::vector<int64_t>>& ids,
             const py::array_t<double, py::array::c_style | py::array::forcecast>& covariances) {
            return ResultList(
                self.UpdateRangeBearing(z, ids ? &*ids : nullptr, Covariances(covariances)));
          },
          py::arg("observations"), py::arg("ids"), py::arg("covariances"))
      .def(
          "associate",
          [](const EkfSlam& self, const Eigen::Ref<const Rows2>& z, const Matrix2& covariance,
             int mode) { return self.Associate(z, covariance, static_cast<Association>(mode)); },
          py::arg("observations"), py::arg("covariance"), py::arg("mode"))
      .def(
          "associate_per_row",
          [](const EkfSlam& self, const Eigen::Ref<const Rows2>& z,
             const py::array_t<double, py::array::c_style | py::array::forcecast>& covariances,
             int mode) {
            return self.Associate(z, Covariances(covariances), static_cast<Association>(mode));
          },
          py::arg("observations"), py::arg("covariances"), py::arg("mode"))
      .def(
          "run",
          [](EkfSlam& self, py::array_t<int64_t, py::array::c_style | py::array::forcecast> t_ns,
             py::array_t<int32_t, py::array::c_style | py::array::forcecast> kind,
             py::array_t<double, py::array::c_style | py::array::forcecast> values,
             std::optional<py::array_t<int64_t, py::array::c_style | py::array::forcecast>>
                 feature_id,
             uint32_t record_kinds_mask) {
            const py::ssize_t n = t_ns.size();
            if (t_ns.ndim() != 1 || kind.ndim() != 1 || kind.size() != n)
              throw std::invalid_argument("run: t_ns and kind must be 1-D of equal length");
            if (values.ndim() != 2 || values.shape(0) != n || values.shape(1) != kEventValueColumns)
              throw std::invalid_argument("run: values must have shape (N, 5)");
            if (feature_id && (feature_id->ndim() != 1 || feature_id->size() != n))
              throw std::invalid_argument("run: feature_id must have shape (N,)");
            BatchEvents ev;
            ev.t_ns = t_ns.data();
            ev.kind = kind.data();
            ev.values = values.data();
            ev.feature_id = feature_id ? feature_id->data() : nullptr;
            ev.n = n;
            ev.record_kinds_mask = record_kinds_mask;
            BatchOutput out;
            {
              py::gil_scoped_release release;
              out = self.Run(ev);
            }
            const auto rows = static_cast<py::ssize_t>(out.t_ns.size());
            std::map<int, std::map<std::string, int64_t>> counts;
            for (int k = 0; k < kNumEventKinds; ++k) counts[k] = CountsDict(out.counts[k]);
            // (t_ns, event_index, poses, pose_covariances, nis, outcome, feature_id, counts)
            return std::make_tuple(ToArray(out.t_ns, {rows}), ToArray(out.event_index, {rows}),
                                   ToArray(out.poses, {rows, 3}),
                                   ToArray(out.pose_covariances, {rows, 3, 3}),
                                   ToArray(out.nis, {n}), ToArray(out.outcome, {n}),
                                   ToArray(out.result_feature_id, {n}), counts);
          },
          py::arg("t_ns"), py::arg("kind"), py::arg("values"), py::arg("feature_id"),
          py::arg("record_kinds_mask"))
      .def_property_readonly("time_ns", &EkfSlam::time_ns)
      .def_property_readonly("vehicle_state_dim", &EkfSlam::vehicle_state_dim)
      .def_property_readonly("num_features", &EkfSlam::num_features)
      .def_property_readonly("pose", &EkfSlam::pose)
      .def_property_readonly("pose_covariance", &EkfSlam::pose_covariance)
      .def_property_readonly("state", &EkfSlam::state)
      .def_property_readonly("covariance", &EkfSlam::covariance)
      .def_property_readonly("feature_ids", &EkfSlam::feature_ids)
      .def_property_readonly("feature_confirmed", &EkfSlam::feature_confirmed)
      .def_property_readonly("feature_positions", &EkfSlam::feature_positions)
      .def_property_readonly("feature_covariances",
                             [](const EkfSlam& self) {
                               const std::vector<Matrix2> c = self.feature_covariances();
                               py::array_t<double> a({static_cast<py::ssize_t>(c.size()),
                                                      py::ssize_t{2}, py::ssize_t{2}});
                               auto r = a.mutable_unchecked<3>();
                               for (size_t k = 0; k < c.size(); ++k)
                                 for (int i = 0; i < 2; ++i)
                                   for (int j = 0; j < 2; ++j) r(k, i, j) = c[k](i, j);
                               return a;
                             })
      .def_property_readonly("odometry_scale", &EkfSlam::odometry_scale)
      .def_property_readonly("counts",
                             [](const EkfSlam& self) { return CountsDict(self.counts()); })
      .def_property_readonly("health",
                             [](const EkfSlam& self) {
                               const InputHealth& h = self.health();
                               return std::map<std::string, double>{
                                   {"velocity_dropout_s", h.velocity_dropout_s},
                                   {"yaw_rate_dropout_s", h.yaw_rate_dropout_s},
                                   {"late_events", double(h.late_events)},
                                   {"jcbb_budget_hits", double(h.jcbb_budget_hits)},
                                   {"deleted_features", double(h.deleted_features)},
                                   {"promoted_features", double(h.promoted_features)}};
                             })
      .def("reset_submap", &EkfSlam::ResetSubmap)
      .def("set_state", &EkfSlam::SetState, py::arg("state"), py::arg("covariance"), py::arg("ids"),
           py::arg("confirmed"))
      .def(
          "time_known_updates",
          [](EkfSlam& self, const Eigen::Ref<const Rows2>& z, const std::vector<int64_t>& ids,
             const Matrix2& covariance) {
            // Bench helper: one single-observation known-id update per row, each timed in
            // C++ (no Python between them), so the bench can show the wrapper's share.
            if (static_cast<size_t>(z.rows()) != ids.size())
              throw std::invalid_argument("time_known_updates: one id per observation row");
            std::vector<double> seconds(ids.size());
            py::gil_scoped_release release;
            for (size_t i = 0; i < ids.size(); ++i) {
              const Rows2 zi = z.row(static_cast<Eigen::Index>(i));
              const std::vector<int64_t> id = {ids[i]};
              const auto t0 = std::chrono::steady_clock::now();
              self.UpdateRangeBearing(zi, &id, covariance);
              seconds[i] =
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            }
            return seconds;
          },
          py::arg("observations"), py::arg("ids"), py::arg("covariance"))
      .def("stream_read_pass", &EkfSlam::StreamReadPass)
      .def("stream_read_write_pass", &EkfSlam::StreamReadWritePass, py::arg("one"),
           py::arg("zero"));
}

}  // namespace cslam::bindings
