// Pose graphs for Python: PoseGraph2/3, IncrementalPoseGraph2/3, their options and
// summaries, the g2o/TORO reader and writers, and the merge of several files as sessions. Poses
// cross as float64 rows: (x, y, psi) for SE(2), (x, y, z, qx, qy, qz, qw) for SE(3). Solves and
// parsing release the GIL.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "bindings.h"
#include "cslam/pose_graph.h"
#include "cslam/pose_graph_incremental.h"
#include "cslam/pose_graph_io.h"
#include "cslam/pose_graph_merge.h"

namespace py = pybind11;

namespace cslam::bindings {
namespace {

using RowsX = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using IdVector = Eigen::Matrix<std::int64_t, Eigen::Dynamic, 1>;

template <class G>
struct Rows;
template <>
struct Rows<Se2Group> {
  static constexpr int kCols = 3;
  static Pose2 ToPose(const Eigen::Ref<const RowsX>& m, Eigen::Index i) {
    return Pose2(m(i, 0), m(i, 1), m(i, 2));
  }
  static void FromPose(const Pose2& p, RowsX* m, Eigen::Index i) { m->row(i) = p.transpose(); }
};
template <>
struct Rows<Se3Group> {
  static constexpr int kCols = 7;
  static Pose3 ToPose(const Eigen::Ref<const RowsX>& m, Eigen::Index i) {
    return Pose3(Eigen::Quaterniond(m(i, 6), m(i, 3), m(i, 4), m(i, 5)),
                 Eigen::Vector3d(m(i, 0), m(i, 1), m(i, 2)));
  }
  static void FromPose(const Pose3& p, RowsX* m, Eigen::Index i) {
    (*m)(i, 0) = p.translation.x();
    (*m)(i, 1) = p.translation.y();
    (*m)(i, 2) = p.translation.z();
    (*m)(i, 3) = p.rotation.x();
    (*m)(i, 4) = p.rotation.y();
    (*m)(i, 5) = p.rotation.z();
    (*m)(i, 6) = p.rotation.w();
  }
};

void RequireCols(const Eigen::Ref<const RowsX>& m, Eigen::Index cols, const char* what) {
  if (m.cols() != cols) {
    throw std::invalid_argument(std::string(what) + " must have " + std::to_string(cols) +
                                " columns, got " + std::to_string(m.cols()));
  }
}

template <class G>
RowsX PosesOf(const PoseGraph<G>& g) {
  RowsX out(static_cast<Eigen::Index>(g.num_nodes()), Rows<G>::kCols);
  Eigen::Index i = 0;
  for (std::int64_t id : g.node_ids()) Rows<G>::FromPose(g.GetPose(id), &out, i++);
  return out;
}

template <class G>
void BindGraph(py::module_& m, const char* name) {
  using Graph = PoseGraph<G>;
  py::class_<Graph>(m, name)
      .def(py::init<>())
      .def(
          "add_nodes",
          [](Graph& g, const Eigen::Ref<const IdVector>& ids,
             const Eigen::Ref<const RowsX>& poses) {
            RequireCols(poses, Rows<G>::kCols, "poses");
            if (poses.rows() != ids.size()) throw std::invalid_argument("ids and poses differ");
            for (Eigen::Index i = 0; i < ids.size(); ++i)
              g.AddNode(ids(i), Rows<G>::ToPose(poses, i));
          },
          py::arg("ids"), py::arg("poses"))
      .def(
          "add_edges",
          [](Graph& g, const Eigen::Ref<const IdVector>& from, const Eigen::Ref<const IdVector>& to,
             const Eigen::Ref<const RowsX>& measurements,
             const Eigen::Ref<const RowsX>& information, int kernel, double width, int kind) {
            RequireCols(measurements, Rows<G>::kCols, "measurements");
            RequireCols(information, G::kDof * G::kDof, "information (flattened D x D rows)");
            const Eigen::Index n = from.size();
            if (to.size() != n || measurements.rows() != n || information.rows() != n) {
              throw std::invalid_argument("edge arrays have different lengths");
            }
            if (kernel < 0 || kernel > 3) throw std::invalid_argument("kernel must be 0..3");
            if (kind < 0 || kind > 2) throw std::invalid_argument("kind must be 0..2");
            const RobustLoss loss{static_cast<RobustKernel>(kernel), width};
            for (Eigen::Index i = 0; i < n; ++i) {
              typename Graph::Information info;
              for (int r = 0; r < G::kDof; ++r) {
                for (int c = 0; c < G::kDof; ++c) info(r, c) = information(i, r * G::kDof + c);
              }
              g.AddEdge(from(i), to(i), Rows<G>::ToPose(measurements, i), info, loss,
                        static_cast<EdgeKind>(kind));
            }
          },
          py::arg("from_ids"), py::arg("to_ids"), py::arg("measurements"), py::arg("information"),
          py::arg("kernel"), py::arg("width"), py::arg("kind"))
      .def("node_ids",
           [](const Graph& g) {
             return IdVector(Eigen::Map<const IdVector>(g.node_ids().data(),
                                                        static_cast<Eigen::Index>(g.num_nodes())));
           })
      .def("poses", &PosesOf<G>)
      .def(
          "set_poses",
          [](Graph& g, const Eigen::Ref<const RowsX>& poses) {
            RequireCols(poses, Rows<G>::kCols, "poses");
            if (poses.rows() != static_cast<Eigen::Index>(g.num_nodes())) {
              throw std::invalid_argument("poses must have one row per node");
            }
            Eigen::Index i = 0;
            for (std::int64_t id : g.node_ids()) g.SetPose(id, Rows<G>::ToPose(poses, i++));
          },
          py::arg("poses"))
      .def("set_fixed", &Graph::SetFixed, py::arg("id"), py::arg("fixed"))
      .def("is_fixed", &Graph::IsFixed, py::arg("id"))
      .def("num_nodes", &Graph::num_nodes)
      .def("num_edges", &Graph::num_edges)
      .def("set_edge_active", &Graph::SetEdgeActive, py::arg("index"), py::arg("active"))
      .def(
          "set_edge_losses",
          [](Graph& g, const std::vector<std::size_t>& indices, int kernel, double width) {
            if (kernel < 0 || kernel > 3) throw std::invalid_argument("kernel must be 0..3");
            for (std::size_t k : indices) {
              g.SetEdgeLoss(k, RobustLoss{static_cast<RobustKernel>(kernel), width});
            }
          },
          py::arg("indices"), py::arg("kernel"), py::arg("width"))
      .def(
          "edge_arrays",
          [](const Graph& g) {
            const auto n = static_cast<Eigen::Index>(g.num_edges());
            IdVector from(n), to(n);
            RowsX meas(n, Rows<G>::kCols), info(n, G::kDof * G::kDof);
            Eigen::VectorXi kind(n), active(n);
            for (Eigen::Index i = 0; i < n; ++i) {
              const auto& e = g.edges()[static_cast<std::size_t>(i)];
              from(i) = e.from_id;
              to(i) = e.to_id;
              Rows<G>::FromPose(e.measurement, &meas, i);
              for (int r = 0; r < G::kDof; ++r) {
                for (int c = 0; c < G::kDof; ++c) info(i, r * G::kDof + c) = e.information(r, c);
              }
              kind(i) = static_cast<int>(e.kind);
              active(i) = e.active ? 1 : 0;
            }
            return py::make_tuple(from, to, meas, info, kind, active);
          },
          "(from_ids, to_ids, measurements, information (M, D*D), kind, active)")
      .def("error", &Graph::Error)
      .def("edge_chi2", &Graph::EdgeChi2)
      .def("optimize", &Graph::Optimize, py::arg("options"),
           py::call_guard<py::gil_scoped_release>())
      .def("optimize_subset", &Graph::OptimizeSubset, py::arg("ids"), py::arg("options"),
           py::call_guard<py::gil_scoped_release>())
      .def(
          "marginal_covariances",
          [](const Graph& g, const std::vector<std::int64_t>& ids) {
            std::vector<typename Graph::Covariance> cov;
            {
              py::gil_scoped_release release;
              cov = g.MarginalCovariances(ids);
            }
            RowsX out(static_cast<Eigen::Index>(cov.size()), G::kDof * G::kDof);
            for (std::size_t k = 0; k < cov.size(); ++k) {
              for (int r = 0; r < G::kDof; ++r) {
                for (int c = 0; c < G::kDof; ++c)
                  out(static_cast<Eigen::Index>(k), r * G::kDof + c) = cov[k](r, c);
              }
            }
            return out;
          },
          py::arg("ids"), "(K, D*D) covariances in the right-perturbation tangent space")
      .def(
          "format_g2o", [](const Graph& g, bool inactive) { return FormatG2o(g, inactive); },
          py::arg("include_inactive") = false);
}

template <class G>
void BindIncremental(py::module_& m, const char* name) {
  using Inc = IncrementalPoseGraph<G>;
  py::class_<Inc>(m, name)
      .def(py::init<const IncrementalOptions&>(), py::arg("options"))
      .def(
          "add_node",
          [](Inc& inc, std::int64_t id, const Eigen::Ref<const RowsX>& pose) {
            RequireCols(pose, Rows<G>::kCols, "pose");
            inc.AddNode(id, Rows<G>::ToPose(pose, 0));
          },
          py::arg("id"), py::arg("pose"))
      .def(
          "add_edge",
          [](Inc& inc, std::int64_t from, std::int64_t to, const Eigen::Ref<const RowsX>& z,
             const Eigen::Ref<const RowsX>& information, int kernel, double width, int kind) {
            RequireCols(z, Rows<G>::kCols, "measurement");
            if (information.rows() != G::kDof || information.cols() != G::kDof) {
              throw std::invalid_argument("information must be D x D");
            }
            typename Inc::Information info = information;
            return inc.AddEdge(from, to, Rows<G>::ToPose(z, 0), info,
                               RobustLoss{static_cast<RobustKernel>(kernel), width},
                               static_cast<EdgeKind>(kind));
          },
          py::arg("from_id"), py::arg("to_id"), py::arg("measurement"), py::arg("information"),
          py::arg("kernel"), py::arg("width"), py::arg("kind"))
      .def("update", &Inc::Update, py::call_guard<py::gil_scoped_release>())
      .def("finish", &Inc::Finish, py::call_guard<py::gil_scoped_release>())
      .def("graph", &Inc::graph, py::return_value_policy::reference_internal);
}

}  // namespace

void BindPoseGraph(py::module_& m) {
  py::class_<OutlierOptions>(m, "OutlierOptions")
      .def(py::init<>())
      .def_readwrite("enabled", &OutlierOptions::enabled)
      .def_readwrite("dcs_phi", &OutlierOptions::dcs_phi)
      .def_readwrite("reject_chi2", &OutlierOptions::reject_chi2)
      .def("validate", &OutlierOptions::validate);
  py::class_<PoseGraphOptions>(m, "PoseGraphOptions")
      .def(py::init<>())
      .def_readwrite("max_iterations", &PoseGraphOptions::max_iterations)
      .def_readwrite("function_tolerance", &PoseGraphOptions::function_tolerance)
      .def_readwrite("gradient_tolerance", &PoseGraphOptions::gradient_tolerance)
      .def_readwrite("parameter_tolerance", &PoseGraphOptions::parameter_tolerance)
      .def_readwrite("initial_trust_region_radius", &PoseGraphOptions::initial_trust_region_radius)
      .def_readwrite("max_solve_seconds", &PoseGraphOptions::max_solve_seconds)
      .def_property(
          "linear_solver",
          [](const PoseGraphOptions& o) { return static_cast<int>(o.linear_solver); },
          [](PoseGraphOptions& o, int v) {
            if (v < 0 || v > 2) throw std::invalid_argument("linear_solver must be 0, 1 or 2");
            o.linear_solver = static_cast<LinearSolver>(v);
          })
      .def_property(
          "sparse_library",
          [](const PoseGraphOptions& o) { return static_cast<int>(o.sparse_library); },
          [](PoseGraphOptions& o, int v) {
            if (v < 0 || v > 1) throw std::invalid_argument("sparse_library must be 0 or 1");
            o.sparse_library = static_cast<SparseLibrary>(v);
          })
      .def_property(
          "ordering", [](const PoseGraphOptions& o) { return static_cast<int>(o.ordering); },
          [](PoseGraphOptions& o, int v) {
            if (v < 0 || v > 2) throw std::invalid_argument("ordering must be 0, 1 or 2");
            o.ordering = static_cast<Ordering>(v);
          })
      .def_readwrite("num_threads", &PoseGraphOptions::num_threads)
      .def_readwrite("outliers", &PoseGraphOptions::outliers)
      .def("validate", &PoseGraphOptions::validate);
  py::class_<SolveProfile>(m, "SolveProfile")
      .def_readonly("build_seconds", &SolveProfile::build_seconds)
      .def_readonly("preprocess_seconds", &SolveProfile::preprocess_seconds)
      .def_readonly("minimizer_seconds", &SolveProfile::minimizer_seconds)
      .def_readonly("residual_seconds", &SolveProfile::residual_seconds)
      .def_readonly("jacobian_seconds", &SolveProfile::jacobian_seconds)
      .def_readonly("linear_solver_seconds", &SolveProfile::linear_solver_seconds)
      .def_readonly("first_linear_solve_seconds", &SolveProfile::first_linear_solve_seconds)
      .def_readonly("postprocess_seconds", &SolveProfile::postprocess_seconds)
      .def_readonly("ordering_seconds", &SolveProfile::ordering_seconds)
      .def_readonly("ordering", &SolveProfile::ordering)
      .def_readonly("ordering_candidates", &SolveProfile::ordering_candidates)
      .def_readonly("factor_nonzeros", &SolveProfile::factor_nonzeros)
      .def_readonly("factor_flops", &SolveProfile::factor_flops)
      .def_readonly("linear_solves", &SolveProfile::linear_solves)
      .def_readonly("residual_evaluations", &SolveProfile::residual_evaluations)
      .def_readonly("jacobian_evaluations", &SolveProfile::jacobian_evaluations);
  py::class_<PoseGraphSummary>(m, "PoseGraphSummary")
      .def_readonly("initial_error", &PoseGraphSummary::initial_error)
      .def_readonly("final_error", &PoseGraphSummary::final_error)
      .def_readonly("initial_cost", &PoseGraphSummary::initial_cost)
      .def_readonly("final_cost", &PoseGraphSummary::final_cost)
      .def_readonly("iterations", &PoseGraphSummary::iterations)
      .def_readonly("successful_iterations", &PoseGraphSummary::successful_iterations)
      .def_readonly("stages", &PoseGraphSummary::stages)
      .def_property_readonly(
          "termination", [](const PoseGraphSummary& s) { return TerminationName(s.termination); })
      .def_readonly("message", &PoseGraphSummary::message)
      .def_readonly("solve_seconds", &PoseGraphSummary::solve_seconds)
      .def_readonly("rejected_edges", &PoseGraphSummary::rejected_edges)
      .def_readonly("profile", &PoseGraphSummary::profile);
  py::class_<IncrementalOptions>(m, "IncrementalOptions")
      .def(py::init<>())
      .def_readwrite("window_nodes", &IncrementalOptions::window_nodes)
      .def_readwrite("local_max_iterations", &IncrementalOptions::local_max_iterations)
      .def_readwrite("global_every", &IncrementalOptions::global_every)
      .def_readwrite("global_max_iterations", &IncrementalOptions::global_max_iterations)
      .def_readwrite("global_max_seconds", &IncrementalOptions::global_max_seconds)
      .def_readwrite("solver", &IncrementalOptions::solver)
      .def("validate", &IncrementalOptions::validate);
  py::class_<UpdateResult>(m, "UpdateResult")
      .def_readonly("global_solve", &UpdateResult::global)
      .def_readonly("optimized_nodes", &UpdateResult::optimized_nodes)
      .def_readonly("summary", &UpdateResult::summary);

  BindGraph<Se2Group>(m, "PoseGraph2");
  BindGraph<Se3Group>(m, "PoseGraph3");
  BindIncremental<Se2Group>(m, "IncrementalPoseGraph2");
  BindIncremental<Se3Group>(m, "IncrementalPoseGraph3");

  py::class_<GraphFile>(m, "GraphFile")
      .def_readonly("dimension", &GraphFile::dimension)
      .def_readonly("fixed_ids", &GraphFile::fixed_ids)
      .def_readonly("skipped_tags", &GraphFile::skipped_tags)
      .def_readonly("lines", &GraphFile::lines)
      .def_property_readonly("format",
                             [](const GraphFile& f) { return static_cast<int>(f.format); })
      .def_readonly("format_note", &GraphFile::format_note)
      .def_property_readonly("num_vertices",
                             [](const GraphFile& f) {
                               return f.dimension == 2 ? f.se2.vertices.size()
                                                       : f.se3.vertices.size();
                             })
      .def_property_readonly("num_edges", [](const GraphFile& f) {
        return f.dimension == 2 ? f.se2.edges.size() : f.se3.edges.size();
      });
  py::register_exception<GraphParseError>(m, "GraphParseError", PyExc_ValueError);
  m.def(
      "read_graph_file",
      [](const std::string& path, int format) {
        if (format < 0 || format > 3) throw std::invalid_argument("format must be 0..3");
        py::gil_scoped_release release;
        return ReadGraphFile(path, static_cast<GraphFormat>(format));
      },
      py::arg("path"), py::arg("format"));
  m.def(
      "parse_graph",
      [](const std::string& text, int format) {
        if (format < 0 || format > 3) throw std::invalid_argument("format must be 0..3");
        py::gil_scoped_release release;
        return ParseGraph(text, static_cast<GraphFormat>(format));
      },
      py::arg("text"), py::arg("format"));
  m.def(
      "build_pose_graph2",
      [](const GraphFile& f, int init, bool repair) {
        if (init < 0 || init > 2) throw std::invalid_argument("init must be 0..2");
        std::size_t repaired = 0;
        py::gil_scoped_release release;
        PoseGraph2 g = BuildPoseGraph2(f, static_cast<InitMode>(init), repair, &repaired);
        return std::make_pair(std::move(g), repaired);
      },
      py::arg("file"), py::arg("init"), py::arg("repair_information"),
      "(graph, number of repaired information matrices)");
  m.def(
      "build_pose_graph3",
      [](const GraphFile& f, int init, bool repair) {
        if (init < 0 || init > 2) throw std::invalid_argument("init must be 0..2");
        std::size_t repaired = 0;
        py::gil_scoped_release release;
        PoseGraph3 g = BuildPoseGraph3(f, static_cast<InitMode>(init), repair, &repaired);
        return std::make_pair(std::move(g), repaired);
      },
      py::arg("file"), py::arg("init"), py::arg("repair_information"),
      "(graph, number of repaired information matrices)");
  py::class_<SessionReport>(m, "SessionReport")
      .def_readonly("name", &SessionReport::name)
      .def_readonly("key_prefix", &SessionReport::key_prefix)
      .def_readonly("vertices", &SessionReport::vertices)
      .def_readonly("duplicate_vertices", &SessionReport::duplicate_vertices)
      .def_readonly("edges", &SessionReport::edges)
      .def_readonly("inter_session_edges", &SessionReport::inter_session_edges)
      .def_readonly("duplicate_edges", &SessionReport::duplicate_edges);
  py::class_<MergeReport>(m, "MergeReport")
      .def_readonly("sessions", &MergeReport::sessions)
      .def_readonly("vertices", &MergeReport::vertices)
      .def_readonly("edges", &MergeReport::edges)
      .def_readonly("duplicate_edges", &MergeReport::duplicate_edges)
      .def_readonly("conflicting_edges", &MergeReport::conflicting_edges)
      .def_readonly("inter_session_edges", &MergeReport::inter_session_edges)
      .def_readonly("components", &MergeReport::components)
      .def_readonly("anchors", &MergeReport::anchors);
  m.def(
      "merge_graph_files",
      [](const std::vector<GraphFile>& files, const std::vector<std::string>& names, int init,
         bool repair) {
        if (init < 0 || init > 2) throw std::invalid_argument("init must be 0..2");
        MergeOptions options;
        options.init = static_cast<InitMode>(init);
        options.repair_information = repair;
        MergeReport report;
        py::gil_scoped_release release;
        GraphFile merged = MergeGraphFiles(files, names, options, &report);
        return std::make_pair(std::move(merged), std::move(report));
      },
      py::arg("files"), py::arg("names"), py::arg("init"), py::arg("repair_information"),
      "(merged file, report): the files as sessions of one graph, duplicates dropped");
  m.def("node_label", &NodeLabel, py::arg("id"), "'a12' for a GTSAM Symbol key, else the id");
  m.def(
      "format_toro", [](const PoseGraph2& g, bool inactive) { return FormatToro(g, inactive); },
      py::arg("graph"), py::arg("include_inactive") = false);
  m.def("write_text_file", &WriteTextFile, py::arg("path"), py::arg("text"));
}

}  // namespace cslam::bindings
