#include "cslam/pose_graph.h"

#include <ceres/ceres.h>

#ifdef CSLAM_HAVE_OPENMP
#include <omp.h>
#endif

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <chrono>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>

#include "pose_graph_ceres.h"
#include "pose_graph_ordering.h"
#include "validation.h"

// OpenBLAS's thread control, when OpenBLAS is loaded (weak: null otherwise).
extern "C" void openblas_set_num_threads(int) __attribute__((weak));
extern "C" int openblas_get_num_threads() __attribute__((weak));

namespace cslam {
namespace {

using internal::EdgeCost;
using internal::MakeLoss;
using internal::OpsOf;
using internal::RightPerturbationManifold;
using internal::SetStoppingOptions;

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// The profile of two stages: times and counts add; the first linear solve is the first's.
SolveProfile AddProfiles(const SolveProfile& a, const SolveProfile& b) {
  SolveProfile s = a;
  s.build_seconds += b.build_seconds;
  s.preprocess_seconds += b.preprocess_seconds;
  s.minimizer_seconds += b.minimizer_seconds;
  s.residual_seconds += b.residual_seconds;
  s.jacobian_seconds += b.jacobian_seconds;
  s.linear_solver_seconds += b.linear_solver_seconds;
  s.postprocess_seconds += b.postprocess_seconds;
  s.ordering_seconds += b.ordering_seconds;
  s.linear_solves += b.linear_solves;
  s.residual_evaluations += b.residual_evaluations;
  s.jacobian_evaluations += b.jacobian_evaluations;
  return s;
}

// chi^2 quantile 0.9999 for 3 and 6 degrees of freedom.
double DefaultRejectChi2(int dof) { return dof == 3 ? 21.1075 : 27.8563; }

}  // namespace

const char* TerminationName(Termination t) {
  switch (t) {
    case Termination::kConverged:
      return "converged";
    case Termination::kMaxIterations:
      return "max_iterations";
    case Termination::kFailure:
      return "failure";
    case Termination::kNothingToSolve:
      return "nothing_to_solve";
  }
  return "unknown";
}

void OutlierOptions::validate() const {
  RequirePositive(dcs_phi, "OutlierOptions.dcs_phi");
  Require(NonNegative(reject_chi2), "OutlierOptions.reject_chi2 must be finite and >= 0");
}

void PoseGraphOptions::validate() const {
  if (max_iterations < 1)
    throw std::invalid_argument("PoseGraphOptions.max_iterations must be >= 1");
  if (!(function_tolerance >= 0.0)) {
    throw std::invalid_argument("PoseGraphOptions.function_tolerance must be >= 0");
  }
  if (!(gradient_tolerance >= 0.0)) {
    throw std::invalid_argument("PoseGraphOptions.gradient_tolerance must be >= 0");
  }
  if (!(parameter_tolerance >= 0.0)) {
    throw std::invalid_argument("PoseGraphOptions.parameter_tolerance must be >= 0");
  }
  RequirePositive(initial_trust_region_radius, "PoseGraphOptions.initial_trust_region_radius");
  RequirePositive(max_solve_seconds, "PoseGraphOptions.max_solve_seconds");
  if (num_threads < 1) throw std::invalid_argument("PoseGraphOptions.num_threads must be >= 1");
  if (sparse_library == SparseLibrary::kSuiteSparse &&
      linear_solver == LinearSolver::kSparseNormalCholesky &&
      !ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE)) {
    throw std::invalid_argument(
        "PoseGraphOptions.sparse_library is SuiteSparse but Ceres was built without it");
  }
  outliers.validate();
}

void internal::SolveWithThreads(const ceres::Solver::Options& so, int num_threads,
                                ceres::Problem* problem, ceres::Solver::Summary* summary) {
#ifdef CSLAM_HAVE_OPENMP
  // CHOLMOD's OpenMP threads follow num_threads too: on a busy machine, idle OpenMP workers
  // spinning beside a single-threaded solve cost more than the factorization itself. Its
  // supernodal loops ask for a fixed team of 4 (the compile-time CHOLMOD_OMP_NUM_THREADS),
  // which omp_set_num_threads cannot bound: a single-threaded solve makes every parallel
  // region inactive instead (one thread): a third less CPU on sphere2500.
  const int omp_threads_before = omp_get_max_threads();
  const int omp_levels_before = omp_get_max_active_levels();
  omp_set_num_threads(num_threads);
  if (num_threads == 1) omp_set_max_active_levels(0);
#endif
  // OpenBLAS keeps its own thread pool (pthread build): it follows num_threads as well.
  const int blas_threads_before =
      openblas_get_num_threads != nullptr ? openblas_get_num_threads() : 0;
  if (openblas_set_num_threads != nullptr) openblas_set_num_threads(num_threads);
  ceres::Solve(so, problem, summary);
  if (openblas_set_num_threads != nullptr) openblas_set_num_threads(blas_threads_before);
#ifdef CSLAM_HAVE_OPENMP
  omp_set_num_threads(omp_threads_before);
  omp_set_max_active_levels(omp_levels_before);
#endif
}

// ----- PoseGraph ----------------------------------------------------------------------

template <class G>
std::size_t PoseGraph<G>::IndexOf(std::int64_t id) const {
  const auto it = index_.find(id);
  if (it == index_.end()) throw std::invalid_argument("unknown node id " + std::to_string(id));
  return it->second;
}

template <class G>
void PoseGraph<G>::AddNode(std::int64_t id, const Pose& pose) {
  using Ops = typename OpsOf<G>::Type;
  if (index_.count(id) != 0) throw std::invalid_argument("node id exists: " + std::to_string(id));
  if (!Ops::Finite(pose))
    throw std::invalid_argument("node pose not finite: " + std::to_string(id));
  index_.emplace(id, ids_.size());
  ids_.push_back(id);
  params_.resize(params_.size() + kParams);
  Ops::Set(Ops::Normalized(pose), params_.data() + (ids_.size() - 1) * kParams);
  fixed_.push_back(0);
}

template <class G>
typename PoseGraph<G>::Pose PoseGraph<G>::GetPose(std::int64_t id) const {
  return OpsOf<G>::Type::Get(params_.data() + IndexOf(id) * kParams);
}

template <class G>
void PoseGraph<G>::SetPose(std::int64_t id, const Pose& pose) {
  using Ops = typename OpsOf<G>::Type;
  const std::size_t i = IndexOf(id);
  if (!Ops::Finite(pose))
    throw std::invalid_argument("node pose not finite: " + std::to_string(id));
  Ops::Set(Ops::Normalized(pose), params_.data() + i * kParams);
}

template <class G>
void PoseGraph<G>::SetFixed(std::int64_t id, bool fixed) {
  fixed_[IndexOf(id)] = fixed ? 1 : 0;
}

template <class G>
bool PoseGraph<G>::IsFixed(std::int64_t id) const {
  return fixed_[IndexOf(id)] != 0;
}

template <class G>
std::size_t PoseGraph<G>::AddEdge(std::int64_t from_id, std::int64_t to_id, const Pose& measurement,
                                  const Information& information, const RobustLoss& loss,
                                  EdgeKind kind) {
  using Ops = typename OpsOf<G>::Type;
  IndexOf(from_id);
  IndexOf(to_id);
  if (from_id == to_id) {
    throw std::invalid_argument("edge from a node to itself: " + std::to_string(from_id));
  }
  if (!Ops::Finite(measurement)) throw std::invalid_argument("edge measurement not finite");
  if (!information.allFinite()) throw std::invalid_argument("edge information not finite");
  if (loss.kernel != RobustKernel::kNone) RequirePositive(loss.width, "RobustLoss.width");
  // Symmetrize (files store one triangle) and require positive definiteness for S.
  const Information omega = 0.5 * (information + information.transpose());
  Eigen::LLT<Information> llt(omega);
  if (llt.info() != Eigen::Success) {
    throw std::invalid_argument("edge information is not positive definite (edge " +
                                std::to_string(from_id) + " -> " + std::to_string(to_id) + ")");
  }
  Edge e;
  e.from_id = from_id;
  e.to_id = to_id;
  e.measurement = Ops::Normalized(measurement);
  e.information = omega;
  e.loss = loss;
  if (kind == EdgeKind::kAuto) {
    kind = (to_id - from_id == 1 || from_id - to_id == 1) ? EdgeKind::kOdometry
                                                          : EdgeKind::kLoopClosure;
  }
  e.kind = kind;
  edges_.push_back(e);
  sqrt_information_.push_back(llt.matrixU());
  return edges_.size() - 1;
}

template <class G>
void PoseGraph<G>::SetEdgeActive(std::size_t index, bool active) {
  if (index >= edges_.size()) throw std::invalid_argument("edge index out of range");
  edges_[index].active = active;
}

template <class G>
void PoseGraph<G>::SetEdgeLoss(std::size_t index, const RobustLoss& loss) {
  if (index >= edges_.size()) throw std::invalid_argument("edge index out of range");
  if (loss.kernel != RobustKernel::kNone) RequirePositive(loss.width, "RobustLoss.width");
  edges_[index].loss = loss;
}

template <class G>
typename PoseGraph<G>::Tangent PoseGraph<G>::Residual(std::size_t edge_index) const {
  using Ops = typename OpsOf<G>::Type;
  if (edge_index >= edges_.size()) throw std::invalid_argument("edge index out of range");
  const Edge& e = edges_[edge_index];
  return Ops::Residual(e.measurement, Ops::Get(params_.data() + index_.at(e.from_id) * kParams),
                       Ops::Get(params_.data() + index_.at(e.to_id) * kParams), nullptr, nullptr);
}

template <class G>
typename PoseGraph<G>::Tangent PoseGraph<G>::EdgeResidual(const Pose& measurement,
                                                          const Pose& x_from, const Pose& x_to,
                                                          Information* J_r_from,
                                                          Information* J_r_to) {
  using Ops = typename OpsOf<G>::Type;
  if ((J_r_from == nullptr) != (J_r_to == nullptr)) {
    Information a, b;
    const Tangent r = Ops::Residual(measurement, x_from, x_to, &a, &b);
    if (J_r_from != nullptr) *J_r_from = a;
    if (J_r_to != nullptr) *J_r_to = b;
    return r;
  }
  return Ops::Residual(measurement, x_from, x_to, J_r_from, J_r_to);
}

template <class G>
Eigen::VectorXd PoseGraph<G>::EdgeChi2() const {
  Eigen::VectorXd chi2(edges_.size());
  for (std::size_t k = 0; k < edges_.size(); ++k) {
    const Tangent r = Residual(k);
    chi2(static_cast<Eigen::Index>(k)) = r.dot(edges_[k].information * r);
  }
  return chi2;
}

template <class G>
double PoseGraph<G>::Error() const {
  double sum = 0.0;
  for (std::size_t k = 0; k < edges_.size(); ++k) {
    if (!edges_[k].active) continue;
    const Tangent r = Residual(k);
    sum += r.dot(edges_[k].information * r);
  }
  return 0.5 * sum;
}

template <class G>
PoseGraphSummary PoseGraph<G>::Solve(const std::vector<char>* variable,
                                     const PoseGraphOptions& options, bool dcs_on_loop_closures,
                                     double dcs_phi, std::vector<std::size_t>* used_edges) {
  PoseGraphSummary summary;
  const auto build_start = Clock::now();
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::TAKE_OWNERSHIP;
  problem_options.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  // The problem is rebuilt per solve and never has blocks removed.
  problem_options.enable_fast_removal = false;
  ceres::Problem problem(problem_options);
  RightPerturbationManifold<G> manifold;

  const std::size_t n = ids_.size();
  std::vector<char> in_problem(n, 0);
  bool any_fixed = false;
  for (std::size_t i = 0; i < n; ++i) any_fixed = any_fixed || fixed_[i] != 0;

  auto is_variable = [&](std::size_t i) {
    if (fixed_[i] != 0) return false;
    if (!any_fixed && i == 0) return false;  // default gauge: the first node
    return variable == nullptr || (*variable)[i] != 0;
  };

  int free_residuals = 0;
  for (std::size_t k = 0; k < edges_.size(); ++k) {
    const Edge& e = edges_[k];
    if (!e.active) continue;
    const std::size_t a = index_.at(e.from_id);
    const std::size_t b = index_.at(e.to_id);
    const bool va = is_variable(a);
    const bool vb = is_variable(b);
    if (variable != nullptr && !va && !vb) continue;  // not touching the subset
    RobustLoss loss = e.loss;
    if (dcs_on_loop_closures && e.kind == EdgeKind::kLoopClosure) {
      loss = RobustLoss{RobustKernel::kDcs, dcs_phi};
    }
    double* pa = params_.data() + a * kParams;
    double* pb = params_.data() + b * kParams;
    problem.AddResidualBlock(new EdgeCost<G>(e.measurement, sqrt_information_[k]),
                             MakeLoss(loss).release(), pa, pb);
    for (std::size_t idx : {a, b}) {
      if (in_problem[idx] != 0) continue;
      in_problem[idx] = 1;
      double* p = params_.data() + idx * kParams;
      problem.SetManifold(p, &manifold);
      if (!is_variable(idx)) problem.SetParameterBlockConstant(p);
    }
    if (va || vb) ++free_residuals;
    if (used_edges != nullptr) used_edges->push_back(k);
  }

  if (free_residuals == 0) {
    summary.termination = Termination::kNothingToSolve;
    summary.message = "no active edge touches a free node";
    return summary;
  }

  // Our node ordering, given to Ceres as one elimination group per node.
  std::shared_ptr<ceres::ParameterBlockOrdering> ordering;
  if (options.ordering != Ordering::kAmd &&
      options.linear_solver == LinearSolver::kSparseNormalCholesky &&
      options.sparse_library == SparseLibrary::kSuiteSparse) {
    const auto ordering_start = Clock::now();
    std::vector<int> slot(n, -1);
    std::vector<std::size_t> free_nodes;
    for (std::size_t i = 0; i < n; ++i) {
      if (in_problem[i] != 0 && is_variable(i)) {
        slot[i] = static_cast<int>(free_nodes.size());
        free_nodes.push_back(i);
      }
    }
    std::vector<std::pair<int, int>> pairs;
    pairs.reserve(used_edges != nullptr ? used_edges->size() : edges_.size());
    for (const Edge& e : edges_) {
      if (!e.active) continue;
      const int a = slot[index_.at(e.from_id)];
      const int b = slot[index_.at(e.to_id)];
      if (a >= 0 && b >= 0) pairs.emplace_back(a, b);
    }
    std::vector<NodeOrderingMethod> methods = {NodeOrderingMethod::kMetis,
                                               NodeOrderingMethod::kNesdis};
    if (options.ordering == Ordering::kAuto)
      methods.insert(methods.begin(), NodeOrderingMethod::kAmd);
    const NodeOrdering node_order = FillReducingOrdering(
        static_cast<int>(free_nodes.size()), pairs, methods, options.ordering == Ordering::kAuto);
    ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (std::size_t k = 0; k < node_order.order.size(); ++k) {
      const std::size_t node = free_nodes[static_cast<std::size_t>(node_order.order[k])];
      ordering->AddElementToGroup(params_.data() + node * kParams, static_cast<int>(k));
    }
    const int last_group = static_cast<int>(node_order.order.size());
    for (std::size_t i = 0; i < n; ++i) {
      if (in_problem[i] != 0 && slot[i] < 0) {
        ordering->AddElementToGroup(params_.data() + i * kParams, last_group);
      }
    }
    summary.profile.ordering = NodeOrderingName(node_order.method);
    summary.profile.ordering_candidates = node_order.candidates;
    summary.profile.factor_nonzeros = node_order.factor_nonzeros * kDof * kDof;
    summary.profile.factor_flops = node_order.factor_flops * kDof * kDof * kDof;
    summary.profile.ordering_seconds = SecondsSince(ordering_start);
  }

  ceres::Solver::Options so;
  so.minimizer_type = ceres::TRUST_REGION;
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  switch (options.linear_solver) {
    case LinearSolver::kSparseNormalCholesky:
      so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
      break;
    case LinearSolver::kDenseNormalCholesky:
      so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
      break;
    case LinearSolver::kConjugateGradients:
      so.linear_solver_type = ceres::CGNR;
      break;
  }
  so.sparse_linear_algebra_library_type = options.sparse_library == SparseLibrary::kSuiteSparse
                                              ? ceres::SUITE_SPARSE
                                              : ceres::EIGEN_SPARSE;
  SetStoppingOptions(options, &so);
  if (ordering) so.linear_solver_ordering = ordering;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;

  summary.profile.build_seconds = SecondsSince(build_start);
  ceres::Solver::Summary cs;
  internal::SolveWithThreads(so, options.num_threads, &problem, &cs);
  SolveProfile& prof = summary.profile;
  prof.preprocess_seconds = cs.preprocessor_time_in_seconds;
  prof.minimizer_seconds = cs.minimizer_time_in_seconds;
  prof.residual_seconds = cs.residual_evaluation_time_in_seconds;
  prof.jacobian_seconds = cs.jacobian_evaluation_time_in_seconds;
  prof.linear_solver_seconds = cs.linear_solver_time_in_seconds;
  prof.postprocess_seconds = cs.postprocessor_time_in_seconds;
  prof.linear_solves = cs.num_linear_solves;
  prof.residual_evaluations = cs.num_residual_evaluations;
  prof.jacobian_evaluations = cs.num_jacobian_evaluations;
  // Iteration 0 is the evaluation at the start; iteration 1 ran the first linear solve.
  if (cs.iterations.size() > 1) {
    prof.first_linear_solve_seconds = cs.iterations[1].step_solver_time_in_seconds;
  }
  internal::SetOutcome(cs, &summary);
  // Ceres keeps the best point; wrap the stored angles (SE(2)) / normalize (SE(3)).
  using Ops = typename OpsOf<G>::Type;
  for (std::size_t i = 0; i < n; ++i) {
    if (in_problem[i] == 0) continue;
    double* p = params_.data() + i * kParams;
    Ops::Set(Ops::Normalized(Ops::Get(p)), p);
  }
  return summary;
}

template <class G>
PoseGraphSummary PoseGraph<G>::Optimize(const PoseGraphOptions& options) {
  return OptimizeSubset({}, options);
}

template <class G>
PoseGraphSummary PoseGraph<G>::OptimizeSubset(const std::vector<std::int64_t>& variable_ids,
                                              const PoseGraphOptions& options) {
  options.validate();
  const auto t0 = Clock::now();
  std::vector<char> variable;
  const std::vector<char>* subset = nullptr;
  if (!variable_ids.empty()) {
    variable.assign(ids_.size(), 0);
    for (std::int64_t id : variable_ids) variable[IndexOf(id)] = 1;
    subset = &variable;
  }
  // A subset solve reports the error of the edges it touches: summing every edge would cost
  // more than a small local solve.
  std::vector<std::size_t> used;
  auto partial_error = [&]() {
    double sum = 0.0;
    for (std::size_t k : used) {
      if (!edges_[k].active) continue;
      const Tangent r = Residual(k);
      sum += r.dot(edges_[k].information * r);
    }
    return 0.5 * sum;
  };
  double initial_error = 0.0;
  if (subset == nullptr) initial_error = Error();
  PoseGraphSummary summary;
  if (!options.outliers.enabled) {
    summary = Solve(subset, options, false, 0.0, &used);
  } else {
    // Stage 1: DCS on every loop closure. Stage 2: switch off the loop closures still
    // inconsistent with the robust solution; re-solve the rest with their own kernels.
    PoseGraphSummary robust = Solve(subset, options, true, options.outliers.dcs_phi, &used);
    const double threshold =
        options.outliers.reject_chi2 > 0.0 ? options.outliers.reject_chi2 : DefaultRejectChi2(kDof);
    const Eigen::VectorXd chi2 = EdgeChi2();
    std::vector<std::size_t> rejected;
    for (std::size_t k = 0; k < edges_.size(); ++k) {
      if (edges_[k].active && edges_[k].kind == EdgeKind::kLoopClosure &&
          chi2(static_cast<Eigen::Index>(k)) > threshold) {
        edges_[k].active = false;
        rejected.push_back(k);
      }
    }
    used.clear();
    summary = Solve(subset, options, false, 0.0, &used);
    summary.initial_cost = robust.initial_cost;
    summary.iterations += robust.iterations;
    summary.successful_iterations += robust.successful_iterations;
    summary.stages = 2;
    summary.profile = AddProfiles(robust.profile, summary.profile);
    if (robust.termination == Termination::kFailure) summary.termination = robust.termination;
    summary.rejected_edges = std::move(rejected);
  }
  summary.initial_error = subset == nullptr ? initial_error : summary.initial_cost;
  summary.final_error = subset == nullptr ? Error() : partial_error();
  summary.solve_seconds = SecondsSince(t0);
  return summary;
}

template <class G>
std::vector<typename PoseGraph<G>::Covariance> PoseGraph<G>::MarginalCovariances(
    const std::vector<std::int64_t>& ids) const {
  // Ceres needs mutable parameter pointers; work on a copy so the method stays const.
  std::vector<double> params = params_;
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.enable_fast_removal = false;
  ceres::Problem problem(problem_options);
  RightPerturbationManifold<G> manifold;
  bool any_fixed = false;
  for (char f : fixed_) any_fixed = any_fixed || f != 0;
  std::vector<char> in_problem(ids_.size(), 0);
  for (std::size_t k = 0; k < edges_.size(); ++k) {
    const Edge& e = edges_[k];
    if (!e.active) continue;
    const std::size_t a = index_.at(e.from_id);
    const std::size_t b = index_.at(e.to_id);
    problem.AddResidualBlock(new EdgeCost<G>(e.measurement, sqrt_information_[k]),
                             MakeLoss(e.loss).release(), params.data() + a * kParams,
                             params.data() + b * kParams);
    for (std::size_t idx : {a, b}) {
      if (in_problem[idx] != 0) continue;
      in_problem[idx] = 1;
      double* p = params.data() + idx * kParams;
      problem.SetManifold(p, &manifold);
      if (fixed_[idx] != 0 || (!any_fixed && idx == 0)) problem.SetParameterBlockConstant(p);
    }
  }
  std::vector<Covariance> out;
  std::vector<std::pair<const double*, const double*>> blocks;
  std::vector<std::size_t> indices;
  for (std::int64_t id : ids) {
    const std::size_t i = IndexOf(id);
    if (in_problem[i] == 0) {
      throw std::invalid_argument("node " + std::to_string(id) + " has no active edge");
    }
    indices.push_back(i);
    const double* p = params.data() + i * kParams;
    blocks.emplace_back(p, p);
  }
  ceres::Covariance::Options co;
  co.algorithm_type = ceres::SPARSE_QR;
  co.sparse_linear_algebra_library_type =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ? ceres::SUITE_SPARSE
                                                                            : ceres::EIGEN_SPARSE;
  co.apply_loss_function = true;
  co.num_threads = 1;
  ceres::Covariance covariance(co);
  if (!covariance.Compute(blocks, &problem)) {
    throw std::runtime_error("marginal covariance: the information matrix is rank deficient");
  }
  for (std::size_t k = 0; k < indices.size(); ++k) {
    Eigen::Matrix<double, kDof, kDof, Eigen::RowMajor> c;
    covariance.GetCovarianceBlockInTangentSpace(blocks[k].first, blocks[k].second, c.data());
    out.push_back(c);
  }
  return out;
}

template class PoseGraph<Se2Group>;
template class PoseGraph<Se3Group>;

}  // namespace cslam
