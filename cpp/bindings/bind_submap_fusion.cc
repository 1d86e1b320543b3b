// CLSF sub-map fusion and constellation alignment for Python (thin: conversion only; the
// typed API is python/cslam_hil/core/clsf.py). Features cross as (n, 2) arrays.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <vector>

#include "bindings.h"
#include "cslam/feature_alignment.h"
#include "cslam/submap_fusion.h"

namespace py = pybind11;

namespace cslam::bindings {
namespace {

using PointRows = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;

LocalMap MakeLocalMap(int vehicle_id, const Pose2& pose, const std::vector<std::int64_t>& ids,
                      const Eigen::Ref<const PointRows>& features_m,
                      const Eigen::Ref<const Eigen::MatrixXd>& covariance) {
  LocalMap lm;
  lm.vehicle_id = vehicle_id;
  lm.pose = pose;
  lm.feature_ids = ids;
  lm.features_m = features_m.transpose();
  lm.covariance = covariance;
  lm.validate();
  return lm;
}

}  // namespace

void BindSubmapFusion(py::module_& m) {
  py::class_<LocalMap>(m, "LocalMap")
      .def(py::init(&MakeLocalMap), py::arg("vehicle_id"), py::arg("pose"), py::arg("feature_ids"),
           py::arg("features_m"), py::arg("covariance"))
      .def_readonly("vehicle_id", &LocalMap::vehicle_id)
      .def_readonly("pose", &LocalMap::pose)
      .def_readonly("feature_ids", &LocalMap::feature_ids)
      .def_property_readonly(
          "features_m", [](const LocalMap& lm) { return PointRows(lm.features_m.transpose()); })
      .def_readonly("covariance", &LocalMap::covariance);

  m.def(
      "clsf_transform_local_state",
      [](const Pose2& origin, const Eigen::VectorXd& local_state) {
        Eigen::MatrixXd J_o, J_l;
        Eigen::VectorXd out = TransformLocalState(origin, local_state, &J_o, &J_l);
        return std::make_tuple(out, J_o, J_l);
      },
      py::arg("origin"), py::arg("local_state"), "(o (+) local, J_out_origin, J_out_local)");

  py::class_<FusionPolicy>(m, "FusionPolicy")
      .def(py::init<>())
      .def_readwrite("every_ns", &FusionPolicy::every_ns)
      .def_readwrite("every_distance_m", &FusionPolicy::every_distance_m)
      .def_readwrite("every_features", &FusionPolicy::every_features)
      .def("validate", &FusionPolicy::validate)
      .def("due", &FusionPolicy::Due, py::arg("now_ns"), py::arg("last_fusion_ns"),
           py::arg("distance_in_submap_m"), py::arg("local_features"));

  py::class_<FusionOptions>(m, "FusionOptions")
      .def(py::init<>())
      .def_property(
          "known_ids",
          [](const FusionOptions& o) {
            return o.association == FusionOptions::Association::kKnownIds;
          },
          [](FusionOptions& o, bool known) {
            o.association =
                known ? FusionOptions::Association::kKnownIds : FusionOptions::Association::kGated;
          })
      .def_readwrite("gate_chi2", &FusionOptions::gate_chi2)
      .def_readwrite("jcbb_joint_probability", &FusionOptions::jcbb_joint_probability)
      .def_readwrite("jcbb_max_nodes", &FusionOptions::jcbb_max_nodes)
      .def_readwrite("known_id_reject_chi2", &FusionOptions::known_id_reject_chi2)
      .def_readwrite("known_id_reject_min_label", &FusionOptions::known_id_reject_min_label)
      .def_readwrite("innovation_jitter_m2", &FusionOptions::innovation_jitter_m2)
      .def_readwrite("check_psd", &FusionOptions::check_psd)
      .def_readwrite("psd_tolerance", &FusionOptions::psd_tolerance)
      .def("validate", &FusionOptions::validate);

  py::class_<FusionSummary>(m, "FusionSummary")
      .def_readonly("vehicles", &FusionSummary::vehicles)
      .def_readonly("duplicates_found", &FusionSummary::duplicates_found)
      .def_readonly("features_added", &FusionSummary::features_added)
      .def_readonly("known_id_rejected", &FusionSummary::known_id_rejected)
      .def_readonly("jcbb_nodes", &FusionSummary::jcbb_nodes)
      .def_readonly("global_features", &FusionSummary::global_features)
      .def_readonly("max_constraint_chi2", &FusionSummary::max_constraint_chi2)
      .def_readonly("joint_constraint_chi2", &FusionSummary::joint_constraint_chi2)
      .def_readonly("position_trace_before_m2", &FusionSummary::position_trace_before_m2)
      .def_readonly("position_trace_after_m2", &FusionSummary::position_trace_after_m2)
      .def_readonly("trace_reduction", &FusionSummary::trace_reduction)
      .def_readonly("psd_ok", &FusionSummary::psd_ok)
      .def_readonly("elapsed_s", &FusionSummary::elapsed_s);

  py::class_<SubmapFusion>(m, "SubmapFusion")
      .def(py::init<const FusionOptions&>(), py::arg("options"))
      .def("add_vehicle", &SubmapFusion::AddVehicle, py::arg("vehicle_id"), py::arg("origin"),
           py::arg("origin_covariance"))
      .def(
          "fuse",
          [](SubmapFusion& f, const std::vector<LocalMap>& maps) {
            py::gil_scoped_release release;
            return f.Fuse(maps);
          },
          py::arg("local_maps"))
      .def("marginalize_features", &SubmapFusion::MarginalizeFeatures, py::arg("labels"))
      .def(
          "vehicle_global_pose",
          [](const SubmapFusion& f, const LocalMap& lm) {
            const GlobalPose g = f.VehicleGlobalPose(lm);
            return std::make_tuple(g.pose, g.covariance);
          },
          py::arg("local_map"), "(pose, covariance) of o_i (+) x_v")
      .def_property_readonly("state", &SubmapFusion::state)
      .def_property_readonly("covariance", &SubmapFusion::covariance)
      .def_property_readonly("feature_ids", &SubmapFusion::feature_ids)
      .def_property_readonly("vehicle_ids", &SubmapFusion::vehicle_ids)
      .def_property_readonly("num_features", &SubmapFusion::num_features)
      .def("origin_index", &SubmapFusion::OriginIndex, py::arg("vehicle_id"))
      .def("feature_index", &SubmapFusion::FeatureIndex, py::arg("k"))
      .def("feature_positions",
           [](const SubmapFusion& f) { return PointRows(f.FeaturePositions().transpose()); });

  py::class_<AlignmentOptions>(m, "AlignmentOptions")
      .def(py::init<>())
      .def_readwrite("inlier_distance_m", &AlignmentOptions::inlier_distance_m)
      .def_readwrite("pair_distance_tolerance_m", &AlignmentOptions::pair_distance_tolerance_m)
      .def_readwrite("min_pair_length_m", &AlignmentOptions::min_pair_length_m)
      .def_readwrite("min_inliers", &AlignmentOptions::min_inliers)
      .def_readwrite("ambiguity_margin", &AlignmentOptions::ambiguity_margin)
      .def_readwrite("max_hypotheses", &AlignmentOptions::max_hypotheses)
      .def_readwrite("seed", &AlignmentOptions::seed)
      .def_readwrite("point_sigma_m", &AlignmentOptions::point_sigma_m)
      .def("validate", &AlignmentOptions::validate);

  py::class_<AlignmentResult>(m, "AlignmentResult")
      .def_readonly("aligned", &AlignmentResult::aligned)
      .def_readonly("reason", &AlignmentResult::reason)
      .def_readonly("T_global_local", &AlignmentResult::T_global_local)
      .def_readonly("covariance", &AlignmentResult::covariance)
      .def_readonly("inliers", &AlignmentResult::inliers)
      .def_readonly("runner_up_inliers", &AlignmentResult::runner_up_inliers)
      .def_readonly("hypotheses", &AlignmentResult::hypotheses)
      .def_readonly("rms_residual_m", &AlignmentResult::rms_residual_m)
      .def_readonly("correspondences", &AlignmentResult::correspondences);

  m.def(
      "align_constellations",
      [](const Eigen::Ref<const PointRows>& local_m, const Eigen::Ref<const PointRows>& global_m,
         const AlignmentOptions& options) {
        const Eigen::Matrix2Xd l = local_m.transpose();
        const Eigen::Matrix2Xd g = global_m.transpose();
        py::gil_scoped_release release;
        return AlignConstellations(l, g, options);
      },
      py::arg("local_m"), py::arg("global_m"), py::arg("options"));
}

}  // namespace cslam::bindings
