// Place recognition and loop verification for Python. Scans cross as float64 (2, N) arrays
// (the transpose of an (N, 2) C-ordered array maps without a copy); keypoint fields and
// hashes come back as numpy views or moved matrices. Extraction, queries and verification
// release the GIL.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "bindings.h"
#include "cslam/loop_verification.h"
#include "cslam/place_recognition.h"

namespace py = pybind11;

namespace cslam::bindings {
namespace {

using Points = Eigen::Ref<const Eigen::Matrix2Xd>;
using IndexPairs = Eigen::Matrix<int, Eigen::Dynamic, 2, Eigen::RowMajor>;

std::vector<Correspondence> ToCorrespondences(const Eigen::Ref<const IndexPairs>& pairs) {
  std::vector<Correspondence> out(static_cast<size_t>(pairs.rows()));
  for (Eigen::Index i = 0; i < pairs.rows(); ++i) {
    out[static_cast<size_t>(i)] = {pairs(i, 0), pairs(i, 1), 0.0};
  }
  return out;
}

IndexPairs FromCorrespondences(const std::vector<Correspondence>& c) {
  IndexPairs out(static_cast<Eigen::Index>(c.size()), 2);
  for (size_t i = 0; i < c.size(); ++i) {
    out(static_cast<Eigen::Index>(i), 0) = c[i].a;
    out(static_cast<Eigen::Index>(i), 1) = c[i].b;
  }
  return out;
}

}  // namespace

void BindPlaceRecognition(py::module_& m) {
  py::class_<ScanKeypointOptions>(m, "ScanKeypointOptions")
      .def(py::init<>())
      .def_readwrite("curvature_radius_m", &ScanKeypointOptions::curvature_radius_m)
      .def_readwrite("min_neighbors_per_side", &ScanKeypointOptions::min_neighbors_per_side)
      .def_readwrite("max_gap_m", &ScanKeypointOptions::max_gap_m)
      .def_readwrite("min_curvature", &ScanKeypointOptions::min_curvature)
      .def_readwrite("nms_radius_m", &ScanKeypointOptions::nms_radius_m)
      .def_readwrite("max_keypoints", &ScanKeypointOptions::max_keypoints)
      .def_readwrite("support_radius_m", &ScanKeypointOptions::support_radius_m)
      .def_readwrite("inner_radius_m", &ScanKeypointOptions::inner_radius_m)
      .def_readwrite("num_rings", &ScanKeypointOptions::num_rings)
      .def_readwrite("num_sectors", &ScanKeypointOptions::num_sectors)
      .def_readwrite("max_point_weight_m", &ScanKeypointOptions::max_point_weight_m)
      .def("validate", &ScanKeypointOptions::Validate)
      .def("descriptor_size", &ScanKeypointOptions::DescriptorSize);

  py::class_<ScanKeypoints>(m, "ScanKeypoints")
      .def_readonly("positions_m", &ScanKeypoints::positions_m)
      .def_readonly("orientation_rad", &ScanKeypoints::orientation_rad)
      .def_readonly("curvature", &ScanKeypoints::curvature)
      .def_readonly("point_index", &ScanKeypoints::point_index)
      .def_readonly("descriptors", &ScanKeypoints::descriptors)
      .def("__len__", [](const ScanKeypoints& k) { return k.positions_m.cols(); });

  m.def(
      "extract_scan_keypoints",
      [](const Points& points_m, const ScanKeypointOptions& options) {
        py::gil_scoped_release release;
        return ExtractScanKeypoints(points_m, options);
      },
      py::arg("points_m"), py::arg("options"),
      "Corner keypoints of a (2, N) scan in beam order with their shape contexts.");

  py::class_<HalocOptions>(m, "HalocOptions")
      .def(py::init<>())
      .def_readwrite("num_projections", &HalocOptions::num_projections)
      .def_readwrite("bucket_edges_m", &HalocOptions::bucket_edges_m)
      .def_readwrite("seed", &HalocOptions::seed)
      .def("validate", &HalocOptions::Validate)
      .def("hash_size", &HalocOptions::HashSize);

  py::class_<HalocHasher>(m, "HalocHasher")
      .def(py::init<int, const HalocOptions&>(), py::arg("descriptor_size"), py::arg("options"))
      .def(
          "hash",
          [](const HalocHasher& h, const ScanKeypoints& k) {
            py::gil_scoped_release release;
            return h.Hash(k);
          },
          py::arg("keypoints"))
      .def_property_readonly("projections", &HalocHasher::projections);

  m.def(
      "haloc_distance",
      [](const Eigen::Ref<const Eigen::VectorXf>& a, const Eigen::Ref<const Eigen::VectorXf>& b) {
        return HalocDistance(a, b);
      },
      py::arg("a"), py::arg("b"));

  py::class_<ScanContextOptions>(m, "ScanContextOptions")
      .def(py::init<>())
      .def_readwrite("num_rings", &ScanContextOptions::num_rings)
      .def_readwrite("num_sectors", &ScanContextOptions::num_sectors)
      .def_readwrite("max_range_m", &ScanContextOptions::max_range_m)
      .def_readwrite("min_common_sectors", &ScanContextOptions::min_common_sectors)
      .def("validate", &ScanContextOptions::Validate);

  py::class_<ScanContext>(m, "ScanContext")
      .def_readonly("cells", &ScanContext::cells)
      .def_readonly("ring_key", &ScanContext::ring_key);

  m.def(
      "make_scan_context",
      [](const Points& points_m, const ScanContextOptions& options) {
        py::gil_scoped_release release;
        return MakeScanContext(points_m, options);
      },
      py::arg("points_m"), py::arg("options"));
  m.def(
      "scan_context_distance",
      [](const ScanContext& a, const ScanContext& b, int min_common_sectors) {
        const ScanContextMatch match = ScanContextDistance(a, b, min_common_sectors);
        return py::make_tuple(match.distance, match.shift);
      },
      py::arg("a"), py::arg("b"), py::arg("min_common_sectors"),
      "(distance 0..1, column shift of b to best match a).");

  py::class_<RetrievalOptions>(m, "RetrievalOptions")
      .def(py::init<>())
      .def_readwrite("k", &RetrievalOptions::k)
      .def_readwrite("exclude_recent_keyframes", &RetrievalOptions::exclude_recent_keyframes)
      .def_readwrite("exclude_window_ns", &RetrievalOptions::exclude_window_ns)
      .def_readwrite("ring_key_candidates", &RetrievalOptions::ring_key_candidates)
      .def("validate", &RetrievalOptions::Validate);

  py::class_<PlaceCandidate>(m, "PlaceCandidate")
      .def_readonly("index", &PlaceCandidate::index)
      .def_readonly("keyframe_id", &PlaceCandidate::keyframe_id)
      .def_readonly("distance", &PlaceCandidate::distance)
      .def_readonly("shift", &PlaceCandidate::shift);

  py::class_<HalocDatabase>(m, "HalocDatabase")
      .def(py::init<int, const RetrievalOptions&>(), py::arg("hash_size"), py::arg("options"))
      .def("add", &HalocDatabase::Add, py::arg("keyframe_id"), py::arg("stamp_ns"), py::arg("hash"))
      .def("query", &HalocDatabase::Query, py::arg("hash"), py::arg("stamp_ns"), py::arg("k") = -1,
           py::call_guard<py::gil_scoped_release>())
      .def("query_brute_force", &HalocDatabase::QueryBruteForce, py::arg("hash"),
           py::arg("stamp_ns"), py::arg("k") = -1, py::call_guard<py::gil_scoped_release>())
      .def("__len__", &HalocDatabase::size);

  py::class_<ScanContextDatabase>(m, "ScanContextDatabase")
      .def(py::init<const ScanContextOptions&, const RetrievalOptions&>(),
           py::arg("context_options"), py::arg("options"))
      .def("add", &ScanContextDatabase::Add, py::arg("keyframe_id"), py::arg("stamp_ns"),
           py::arg("context"))
      .def("query", &ScanContextDatabase::Query, py::arg("context"), py::arg("stamp_ns"),
           py::arg("k") = -1, py::call_guard<py::gil_scoped_release>())
      .def("query_brute_force", &ScanContextDatabase::QueryBruteForce, py::arg("context"),
           py::arg("stamp_ns"), py::arg("k") = -1, py::call_guard<py::gil_scoped_release>())
      .def("__len__", &ScanContextDatabase::size);

  py::class_<LoopVerificationOptions>(m, "LoopVerificationOptions")
      .def(py::init<>())
      .def_readwrite("max_descriptor_distance", &LoopVerificationOptions::max_descriptor_distance)
      .def_readwrite("matches_per_keypoint", &LoopVerificationOptions::matches_per_keypoint)
      .def_readwrite("inlier_threshold_m", &LoopVerificationOptions::inlier_threshold_m)
      .def_readwrite("min_sample_separation_m", &LoopVerificationOptions::min_sample_separation_m)
      .def_readwrite("max_iterations", &LoopVerificationOptions::max_iterations)
      .def_readwrite("min_inliers", &LoopVerificationOptions::min_inliers)
      .def_readwrite("second_hypothesis_ratio", &LoopVerificationOptions::second_hypothesis_ratio)
      .def_readwrite("distinct_displacement_m", &LoopVerificationOptions::distinct_displacement_m)
      .def_readwrite("keypoint_sigma_m", &LoopVerificationOptions::keypoint_sigma_m)
      .def_readwrite("seed", &LoopVerificationOptions::seed)
      .def("validate", &LoopVerificationOptions::Validate);

  py::class_<LoopVerificationResult>(m, "LoopVerificationResult")
      .def_readonly("accepted", &LoopVerificationResult::accepted)
      .def_property_readonly("reason",
                             [](const LoopVerificationResult& r) { return ToString(r.reason); })
      .def_readonly("transform", &LoopVerificationResult::transform)
      .def_readonly("inliers", &LoopVerificationResult::inliers)
      .def_readonly("second_inliers", &LoopVerificationResult::second_inliers)
      .def_readonly("second_transform", &LoopVerificationResult::second_transform)
      .def_readonly("correspondences", &LoopVerificationResult::correspondences)
      .def_readonly("rms_residual_m", &LoopVerificationResult::rms_residual_m)
      .def_readonly("covariance", &LoopVerificationResult::covariance)
      .def_property_readonly("inlier_pairs", [](const LoopVerificationResult& r) {
        return FromCorrespondences(r.inlier_correspondences);
      });

  m.def(
      "match_descriptors",
      [](const Eigen::Ref<const DescriptorMatrix>& a, const Eigen::Ref<const DescriptorMatrix>& b,
         const LoopVerificationOptions& options) {
        std::vector<Correspondence> c;
        {
          py::gil_scoped_release release;
          c = MatchDescriptors(a, b, options);
        }
        Eigen::VectorXd distances(static_cast<Eigen::Index>(c.size()));
        for (size_t i = 0; i < c.size(); ++i) {
          distances(static_cast<Eigen::Index>(i)) = c[i].descriptor_distance;
        }
        return py::make_tuple(FromCorrespondences(c), distances);
      },
      py::arg("a"), py::arg("b"), py::arg("options"),
      "(pairs (M, 2) of keypoint indices a, b; descriptor distances (M,)).");
  m.def(
      "ransac_se2",
      [](const Points& points_a, const Points& points_b, const Eigen::Ref<const IndexPairs>& pairs,
         const LoopVerificationOptions& options) {
        const std::vector<Correspondence> c = ToCorrespondences(pairs);
        py::gil_scoped_release release;
        return RansacSe2(points_a, points_b, c, options);
      },
      py::arg("points_a"), py::arg("points_b"), py::arg("pairs"), py::arg("options"));
  m.def(
      "verify_loop",
      [](const ScanKeypoints& a, const ScanKeypoints& b, const LoopVerificationOptions& options) {
        py::gil_scoped_release release;
        return VerifyLoop(a, b, options);
      },
      py::arg("a"), py::arg("b"), py::arg("options"));
}

}  // namespace cslam::bindings
