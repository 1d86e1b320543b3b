// Pairwise consistency of loop closures for Python: the options and the online filter
// (cslam/loop_consistency.h). Poses cross as length-3 arrays (x, y, psi), covariances as
// 3x3 arrays.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "bindings.h"
#include "cslam/loop_consistency.h"

namespace py = pybind11;

namespace cslam::bindings {

void BindLoopConsistency(py::module_& m) {
  py::class_<PairwiseFilterOptions>(m, "PairwiseFilterOptions")
      .def(py::init<>())
      .def_readwrite("probability", &PairwiseFilterOptions::probability)
      .def_readwrite("chain_probability", &PairwiseFilterOptions::chain_probability)
      .def_property(
          "max_nodes", [](const PairwiseFilterOptions& o) { return o.set.max_nodes; },
          [](PairwiseFilterOptions& o, std::int64_t v) { o.set.max_nodes = v; })
      .def("validate", &PairwiseFilterOptions::validate);

  py::class_<PairwiseConsistencyFilter>(m, "PairwiseConsistencyFilter")
      .def(py::init<const PairwiseFilterOptions&>(), py::arg("options"))
      .def("add_chain", &PairwiseConsistencyFilter::AddChain, py::arg("origin"))
      .def("add_odometry", &PairwiseConsistencyFilter::AddOdometry, py::arg("chain"),
           py::arg("increment"), py::arg("covariance"))
      .def(
          "add_closure",
          [](PairwiseConsistencyFilter& f, int from_chain, std::size_t from, int to_chain,
             std::size_t to, const Pose2& measurement, const Matrix3& covariance) {
            return f.AddClosure(from_chain, to_chain,
                                LoopClosure2{from, to, measurement, covariance});
          },
          py::arg("from_chain"), py::arg("from_node"), py::arg("to_chain"), py::arg("to_node"),
          py::arg("measurement"), py::arg("covariance"),
          "Adds a closure; returns the closures whose acceptance changed")
      .def("accepted", &PairwiseConsistencyFilter::accepted, py::arg("closure"))
      .def("chain_size",
           [](const PairwiseConsistencyFilter& f, int c) { return f.chain(c).size(); })
      .def(
          "drift_covariance",
          [](const PairwiseConsistencyFilter& f, int c, std::size_t a, std::size_t b) {
            return f.chain(c).DriftCovariance(a, b);
          },
          py::arg("chain"), py::arg("a"), py::arg("b"))
      .def("chain_pose", [](const PairwiseConsistencyFilter& f, int c,
                            std::size_t node) { return f.chain(c).pose(node); })
      .def_property_readonly("num_chains", &PairwiseConsistencyFilter::num_chains)
      .def_property_readonly("num_closures", &PairwiseConsistencyFilter::num_closures)
      .def_property_readonly("gate", &PairwiseConsistencyFilter::gate)
      .def_property_readonly("pairs_tested", &PairwiseConsistencyFilter::pairs_tested)
      .def_property_readonly(
          "last_budget_hit",
          [](const PairwiseConsistencyFilter& f) { return f.set().last_budget_hit(); })
      .def_property_readonly(
          "last_nodes", [](const PairwiseConsistencyFilter& f) { return f.set().last_nodes(); });
}

}  // namespace cslam::bindings
