// Pose-graph optimization on SE(2) and SE(3) (docs/algorithms.md, "Pose graphs").
//
// Nodes are poses, edges relative-pose measurements Z_ij with information matrices Omega_ij.
// The error is GTSAM's graph error, so figures compare directly:
//   E = 0.5 * sum_ij r_ij^T Omega_ij r_ij,   r_ij = Log(Z_ij^-1 * X_i^-1 * X_j),
// with Log the exact group logarithm (se2.h: (V^-1 t, psi); se3.h: (V^-1 t, omega)).
// Levenberg-Marquardt on Ceres with analytic Jacobians for right perturbations
// X (+) d = X * Exp(d) (GTSAM's retraction), normal equations factored by CHOLMOD.
//
// Outliers: a per-edge robust kernel (Huber, Cauchy, DCS) bounds an edge's influence. The
// explicit outlier mechanism (OutlierOptions) is dynamic covariance scaling on loop closures
// followed by a hard switch-off of the loop closures that stay inconsistent and a plain
// re-solve: DCS is switchable constraints with the switch variables eliminated in closed form
// (Agarwal et al., ICRA 2013), so it needs no extra variables and keeps LM's sparsity, and
// the final re-solve removes the bias DCS leaves on the inliers it down-weights.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "cslam/se2.h"
#include "cslam/se3.h"

namespace cslam {

enum class RobustKernel {
  kNone,    // plain least squares
  kHuber,   // rho(s) = s for s <= w^2, 2 w sqrt(s) - w^2 beyond (w: whitened residual norm)
  kCauchy,  // rho(s) = w^2 log(1 + s / w^2)
  kDcs,     // dynamic covariance scaling, w = Phi in chi^2 units: weight min(1, 2Phi/(Phi+s))^2
};

struct RobustLoss {
  RobustKernel kernel = RobustKernel::kNone;
  double width = 1.0;  // kernel scale; see RobustKernel (must be > 0)
};

enum class EdgeKind {
  kAuto,         // odometry when the ids are consecutive (|to - from| == 1), else loop closure
  kOdometry,     // trusted sequential constraint: never down-weighted by the outlier mechanism
  kLoopClosure,  // may be down-weighted and switched off by the outlier mechanism
};

enum class LinearSolver {
  kSparseNormalCholesky,  // J^T J factored by a sparse Cholesky (the default, for any size)
  kDenseNormalCholesky,   // dense J^T J: only for graphs of a few hundred nodes
  kConjugateGradients,    // CGNR with Jacobi preconditioning: large graphs, low accuracy
};

enum class SparseLibrary {
  kSuiteSparse,  // CHOLMOD with AMD ordering (the default; requires Ceres with SuiteSparse)
  kEigenSparse,  // Eigen's SimplicialLDLT: slower, no SuiteSparse needed
};

// Fill-reducing ordering of the nodes for the sparse Cholesky (kSparseNormalCholesky with
// kSuiteSparse; other solvers use Ceres' own).
enum class Ordering {
  kAuto,              // the fewest predicted flops of AMD, METIS and CHOLMOD's nested
                      // dissection, analysed on the node graph (the default)
  kAmd,               // Ceres' own block approximate minimum degree
  kNestedDissection,  // the fewer flops of METIS and CHOLMOD's nested dissection
};

struct OutlierOptions {
  bool enabled = false;      // run the explicit outlier mechanism on loop closures
  double dcs_phi = 1.0;      // DCS Phi for the first, robust solve (chi^2 units)
  double reject_chi2 = 0.0;  // loop closures with r^T Omega r above this after the robust solve
                             // are switched off; 0 picks the chi^2 0.9999 quantile of the dof
  void validate() const;
};

struct PoseGraphOptions {
  int max_iterations = 100;                   // LM iterations per solve (>= 1)
  double function_tolerance = 1e-6;           // stop when the relative cost decrease is below
  double gradient_tolerance = 1e-10;          // stop when max |gradient| (tangent space) is below
  double parameter_tolerance = 1e-10;         // stop when |step| / |x| is below
  double initial_trust_region_radius = 1e12;  // 1 / initial LM damping (large: start near GN)
  double max_solve_seconds = 1e6;             // wall-clock bound of one solve
  LinearSolver linear_solver = LinearSolver::kSparseNormalCholesky;  // see LinearSolver
  SparseLibrary sparse_library = SparseLibrary::kSuiteSparse;        // for sparse solvers
  Ordering ordering = Ordering::kAuto;                               // see Ordering
  int num_threads = 1;      // Jacobian evaluation and CHOLMOD OpenMP threads
  OutlierOptions outliers;  // see OutlierOptions
  void validate() const;    // throws std::invalid_argument naming the bad field
};

enum class Termination {
  kConverged,       // a tolerance was met
  kMaxIterations,   // stopped by max_iterations or max_solve_seconds
  kFailure,         // the linear solver or the evaluation failed; poses are left as found
  kNothingToSolve,  // no edge connects a free node
};

const char* TerminationName(Termination t);

// Where one Optimize spent its time (wall seconds, summed over the stages), from Ceres'
// Solver::Summary plus the problem construction around it. linear_solver covers forming
// J^T J and factoring it; the first linear solve also holds CHOLMOD's symbolic analysis,
// while the fill-reducing ordering of the parameter blocks runs in Ceres' preprocessor.
struct SolveProfile {
  double build_seconds = 0.0;               // building the Ceres problem from the graph
  double preprocess_seconds = 0.0;          // Ceres' preprocessor: checks and block ordering
  double minimizer_seconds = 0.0;           // the LM loop (includes the next four)
  double residual_seconds = 0.0;            // cost-only evaluations (trial steps)
  double jacobian_seconds = 0.0;            // residual + Jacobian evaluations (accepted points)
  double linear_solver_seconds = 0.0;       // every linear solve: J^T J, factorization, solve
  double first_linear_solve_seconds = 0.0;  // the first, with the symbolic analysis
  double postprocess_seconds = 0.0;         // Ceres' postprocessor
  double ordering_seconds = 0.0;            // our node ordering (in build_seconds)
  std::string ordering = "ceres-amd";       // the ordering used: ceres-amd, amd, metis, nesdis
  std::string ordering_candidates;          // the orderings tried with their node-level flops
  double factor_nonzeros = 0.0;  // nnz(L) predicted by the node ordering (scalar), 0 if none
  double factor_flops = 0.0;     // flops of one factorization, likewise
  int linear_solves = 0;
  int residual_evaluations = 0;
  int jacobian_evaluations = 0;
};

struct PoseGraphSummary {
  double initial_error = 0.0;  // GTSAM graph error of the active edges before
  double final_error = 0.0;    // ... and after (no robust kernel applied)
  double initial_cost = 0.0;   // the optimized objective 0.5 sum rho(r^T Omega r), before
  double final_cost = 0.0;     // ... and after
  int iterations = 0;          // LM iterations (accepted and rejected steps), all stages
  int successful_iterations = 0;
  int stages = 1;  // solves run: 2 when the outlier mechanism re-solves
  Termination termination = Termination::kConverged;
  std::string message;                      // the solver's reason for stopping
  double solve_seconds = 0.0;               // wall time of Optimize, problem construction included
  std::vector<std::size_t> rejected_edges;  // edges the outlier mechanism switched off
  SolveProfile profile;                     // where the time went
};

struct Se2Group {
  using Pose = Pose2;
  static constexpr int kDof = 3;
};
struct Se3Group {
  using Pose = Pose3;
  static constexpr int kDof = 6;
};

template <class Group>
class PoseGraph {
 public:
  using Pose = typename Group::Pose;
  static constexpr int kDof = Group::kDof;
  using Information = Eigen::Matrix<double, kDof, kDof>;
  using Covariance = Eigen::Matrix<double, kDof, kDof>;
  using Tangent = Eigen::Matrix<double, kDof, 1>;

  struct Edge {
    std::int64_t from_id = 0;
    std::int64_t to_id = 0;
    Pose measurement;         // Z: pose of `to` in the frame of `from`
    Information information;  // Omega, in the tangent order of se2.h / se3.h
    RobustLoss loss;          // per-edge kernel
    EdgeKind kind = EdgeKind::kOdometry;
    bool active = true;  // false: left out of the error and of every solve
  };

  // Adds a node; throws if the id exists. Poses of SE(3) nodes are normalized.
  void AddNode(std::int64_t id, const Pose& pose);
  bool HasNode(std::int64_t id) const { return index_.count(id) != 0; }
  Pose GetPose(std::int64_t id) const;
  void SetPose(std::int64_t id, const Pose& pose);
  // Fixed nodes are held constant (the gauge). With none fixed, the first node added is.
  void SetFixed(std::int64_t id, bool fixed);
  bool IsFixed(std::int64_t id) const;

  // Adds an edge between existing nodes; throws on unknown ids, from == to, a non-finite
  // or non-positive-definite information, or a bad loss width. Returns the edge index.
  std::size_t AddEdge(std::int64_t from_id, std::int64_t to_id, const Pose& measurement,
                      const Information& information, const RobustLoss& loss = {},
                      EdgeKind kind = EdgeKind::kAuto);
  void SetEdgeActive(std::size_t index, bool active);
  void SetEdgeLoss(std::size_t index, const RobustLoss& loss);

  std::size_t num_nodes() const { return ids_.size(); }
  std::size_t num_edges() const { return edges_.size(); }
  const std::vector<std::int64_t>& node_ids() const { return ids_; }  // insertion order
  const std::vector<Edge>& edges() const { return edges_; }

  // r = Log(Z^-1 X_from^-1 X_to) and its Jacobians for right perturbations
  // X (+) d = X Exp(d) of either node (what the optimizer uses; either pointer may be null).
  static Tangent EdgeResidual(const Pose& measurement, const Pose& x_from, const Pose& x_to,
                              Information* J_r_from = nullptr, Information* J_r_to = nullptr);
  // Residual r = Log(Z^-1 X_i^-1 X_j) of one edge (not whitened).
  Tangent Residual(std::size_t edge_index) const;
  // r^T Omega r of every edge (inactive ones included).
  Eigen::VectorXd EdgeChi2() const;
  // GTSAM's graph error 0.5 sum r^T Omega r over the active edges.
  double Error() const;

  // Levenberg-Marquardt over every non-fixed node, warm-started from the current poses.
  PoseGraphSummary Optimize(const PoseGraphOptions& options);
  // The same over the nodes in `variable_ids` only; every other node stays where it is
  // (edges from the subset to it act as anchors). For bounded-time local updates; the
  // summary's errors then cover the edges touching the subset only, and initial_error is
  // the initial cost (equal to it without robust kernels).
  PoseGraphSummary OptimizeSubset(const std::vector<std::int64_t>& variable_ids,
                                  const PoseGraphOptions& options);

  // Marginal covariances of the listed nodes at the current poses, in the tangent space
  // of the right perturbation (GTSAM's Marginals convention), gauge = the fixed nodes.
  // Fixed nodes get zero. Throws std::runtime_error if the information matrix is singular.
  std::vector<Covariance> MarginalCovariances(const std::vector<std::int64_t>& ids) const;

  // Raw parameter block of a node: (x, y, psi) for SE(2); (t, q_xyzw) for SE(3).
  static constexpr int kParams = kDof == 3 ? 3 : 7;

 private:
  std::size_t IndexOf(std::int64_t id) const;
  PoseGraphSummary Solve(const std::vector<char>* variable, const PoseGraphOptions& options,
                         bool dcs_on_loop_closures, double dcs_phi,
                         std::vector<std::size_t>* used_edges);

  std::vector<std::int64_t> ids_;
  std::unordered_map<std::int64_t, std::size_t> index_;
  std::vector<double> params_;  // kParams per node
  std::vector<char> fixed_;
  std::vector<Edge> edges_;
  std::vector<Eigen::Matrix<double, kDof, kDof>> sqrt_information_;  // upper S, S^T S = Omega
};

using PoseGraph2 = PoseGraph<Se2Group>;
using PoseGraph3 = PoseGraph<Se3Group>;
extern template class PoseGraph<Se2Group>;
extern template class PoseGraph<Se3Group>;

}  // namespace cslam
