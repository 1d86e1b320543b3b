// Pose-graph core: SE(3) maps, analytic edge Jacobians against finite differences, the
// optimizer on small graphs with known optima, file parsing errors and round trips.
#include "cslam/pose_graph.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "cslam/pose_graph_io.h"
#include "cslam/se3.h"

namespace cslam {
namespace {

Pose3 RandomPose3(std::mt19937& rng, double scale) {
  std::normal_distribution<double> n(0.0, scale);
  Tangent3 xi;
  for (int k = 0; k < 6; ++k) xi(k) = n(rng);
  return Exp(xi);
}

TEST(Se3, ExpLogRoundTripIncludingSmallAndLargeAngles) {
  std::mt19937 rng(1);
  for (double scale : {1e-9, 1e-5, 1e-2, 0.5, 1.5}) {
    for (int trial = 0; trial < 50; ++trial) {
      std::normal_distribution<double> n(0.0, scale);
      Tangent3 xi;
      for (int k = 0; k < 6; ++k) xi(k) = n(rng);
      if (xi.tail<3>().norm() >= M_PI) continue;
      const Tangent3 back = Log(Exp(xi));
      EXPECT_LT((back - xi).norm(), 1e-12 * std::max(1.0, xi.norm())) << scale;
    }
  }
}

TEST(Se3, ExpMatchesRotationMatrixSeries) {
  // Exp(omega) as a rotation must equal the matrix exponential of [omega]x.
  const Eigen::Vector3d w(0.3, -0.2, 0.9);
  const Eigen::Matrix3d R = ExpSo3(w).toRotationMatrix();
  Eigen::Matrix3d E = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d term = Eigen::Matrix3d::Identity();
  for (int k = 1; k < 30; ++k) {
    term = term * Skew(w) / k;
    E += term;
  }
  EXPECT_LT((R - E).norm(), 1e-14);
}

TEST(Se3, AdjointConjugatesExp) {
  std::mt19937 rng(2);
  const Pose3 T = RandomPose3(rng, 1.0);
  Tangent3 xi;
  xi << 0.1, -0.2, 0.3, 0.05, 0.02, -0.04;
  const Pose3 lhs = Compose(Compose(T, Exp(xi)), Inverse(T));
  const Pose3 rhs = Exp(Tangent3(Adjoint(T) * xi));
  EXPECT_LT((Log(Between(lhs, rhs))).norm(), 1e-13);
}

TEST(Se3, RightJacobianInverseMatchesFiniteDifferences) {
  std::mt19937 rng(3);
  for (double scale : {1e-3, 0.3, 1.0}) {
    const Pose3 T = RandomPose3(rng, scale);
    const Tangent3 r0 = Log(T);
    Matrix6 J_num;
    const double h = 1e-6;
    for (int k = 0; k < 6; ++k) {
      Tangent3 d = Tangent3::Zero();
      d(k) = h;
      J_num.col(k) = (Log(Compose(T, Exp(d))) - Log(Compose(T, Exp(Tangent3(-d))))) / (2 * h);
    }
    EXPECT_LT((RightJacobianInverse(r0) - J_num).norm(), 1e-7) << scale;
  }
}

template <class G>
void CheckEdgeJacobians(const typename G::Pose& xi, const typename G::Pose& xj,
                        const typename G::Pose& z) {
  constexpr int D = G::kDof;
  using Tangent = Eigen::Matrix<double, D, 1>;
  using Mat = Eigen::Matrix<double, D, D>;
  Mat J_i, J_j;
  PoseGraph<G>::EdgeResidual(z, xi, xj, &J_i, &J_j);
  const double h = 1e-6;
  Mat N_i, N_j;
  for (int k = 0; k < D; ++k) {
    Tangent d = Tangent::Zero();
    d(k) = h;
    const Tangent md = -d;
    N_i.col(k) = (PoseGraph<G>::EdgeResidual(z, Compose(xi, Exp(d)), xj) -
                  PoseGraph<G>::EdgeResidual(z, Compose(xi, Exp(md)), xj)) /
                 (2 * h);
    N_j.col(k) = (PoseGraph<G>::EdgeResidual(z, xi, Compose(xj, Exp(d))) -
                  PoseGraph<G>::EdgeResidual(z, xi, Compose(xj, Exp(md)))) /
                 (2 * h);
  }
  EXPECT_LT((J_i - N_i).norm(), 1e-7) << J_i << "\n" << N_i;
  EXPECT_LT((J_j - N_j).norm(), 1e-7) << J_j << "\n" << N_j;
}

TEST(PoseGraph2, EdgeJacobiansMatchFiniteDifferences) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  for (int trial = 0; trial < 30; ++trial) {
    const Pose2 xi(u(rng), u(rng), u(rng));
    const Pose2 xj(u(rng), u(rng), u(rng));
    // Measurements near and far from the current relative pose (small and large residuals).
    const double far = trial % 2 == 0 ? 1e-3 : 0.5;
    const Pose2 z = Compose(Between(xi, xj), Pose2(far * u(rng), far * u(rng), far * u(rng)));
    CheckEdgeJacobians<Se2Group>(xi, xj, z);
  }
}

TEST(PoseGraph3, EdgeJacobiansMatchFiniteDifferences) {
  std::mt19937 rng(8);
  for (int trial = 0; trial < 30; ++trial) {
    const Pose3 xi = RandomPose3(rng, 1.0);
    const Pose3 xj = RandomPose3(rng, 1.0);
    const Pose3 z = Compose(Between(xi, xj), RandomPose3(rng, trial % 2 == 0 ? 1e-3 : 0.4));
    CheckEdgeJacobians<Se3Group>(xi, xj, z);
  }
}

TEST(PoseGraph2, SolvesSquareWithLoopClosureToKnownOptimum) {
  // Four nodes on a unit square, consistent measurements: the optimum has zero error
  // and reproduces the square exactly from a perturbed start.
  PoseGraph2 g;
  const Pose2 step(1.0, 0.0, M_PI / 2);
  Pose2 truth[4] = {Pose2(0, 0, 0), Pose2(1, 0, M_PI / 2), Pose2(1, 1, M_PI),
                    Pose2(0, 1, -M_PI / 2)};
  for (int i = 0; i < 4; ++i) g.AddNode(i, truth[i] + Pose2(0.1 * i, -0.05 * i, 0.1 * i));
  g.SetPose(0, truth[0]);
  Matrix3 info = Matrix3::Identity() * 100.0;
  for (int i = 0; i < 3; ++i) g.AddEdge(i, i + 1, step, info);
  const std::size_t loop = g.AddEdge(3, 0, step, info);
  EXPECT_EQ(g.edges()[loop].kind, EdgeKind::kLoopClosure);
  PoseGraphOptions opt;
  opt.function_tolerance = 1e-14;
  const PoseGraphSummary s = g.Optimize(opt);
  EXPECT_GT(s.initial_error, 1.0);
  EXPECT_LT(s.final_error, 1e-18);
  for (int i = 0; i < 4; ++i) {
    EXPECT_LT((Between(g.GetPose(i), truth[i])).norm(), 1e-9) << i;
  }
  // Few iterations: exact Jacobians give Gauss-Newton-like convergence.
  EXPECT_LE(s.iterations, 8);
}

TEST(PoseGraph3, SolvesConsistentChainWithLoopClosure) {
  std::mt19937 rng(5);
  std::vector<Pose3> truth{Pose3()};
  for (int i = 1; i < 6; ++i) truth.push_back(Compose(truth.back(), RandomPose3(rng, 0.5)));
  PoseGraph3 g;
  for (int i = 0; i < 6; ++i) {
    g.AddNode(i, i == 0 ? truth[0] : Compose(truth[i], RandomPose3(rng, 0.05)));
  }
  const PoseGraph3::Information info = PoseGraph3::Information::Identity() * 50.0;
  for (int i = 0; i < 5; ++i) g.AddEdge(i, i + 1, Between(truth[i], truth[i + 1]), info);
  g.AddEdge(0, 5, Between(truth[0], truth[5]), info);
  PoseGraphOptions opt;
  opt.function_tolerance = 1e-14;
  const PoseGraphSummary s = g.Optimize(opt);
  EXPECT_EQ(s.termination, Termination::kConverged);
  EXPECT_LT(s.final_error, 1e-16);
  for (int i = 0; i < 6; ++i) EXPECT_LT(Log(Between(g.GetPose(i), truth[i])).norm(), 1e-8);
  EXPECT_LE(s.iterations, 8);
}

TEST(PoseGraph2, ErrorIsHalfChi2WithLogResidual) {
  PoseGraph2 g;
  g.AddNode(0, Pose2(0, 0, 0));
  g.AddNode(1, Pose2(1.0, 0.5, 0.3));
  Matrix3 info;
  info << 4, 1, 0, 1, 3, 0.5, 0, 0.5, 2;
  const Pose2 z(0.9, 0.4, 0.25);
  g.AddEdge(0, 1, z, info);
  const Tangent2 r = Log(Between(z, Between(Pose2(0, 0, 0), Pose2(1.0, 0.5, 0.3))));
  EXPECT_NEAR(g.Error(), 0.5 * r.dot(info * r), 1e-15);
}

TEST(PoseGraph, RejectsMisuse) {
  PoseGraph2 g;
  g.AddNode(0, Pose2::Zero());
  EXPECT_THROW(g.AddNode(0, Pose2::Zero()), std::invalid_argument);
  EXPECT_THROW(g.AddEdge(0, 1, Pose2::Zero(), Matrix3::Identity()), std::invalid_argument);
  g.AddNode(1, Pose2::Zero());
  EXPECT_THROW(g.AddEdge(0, 1, Pose2::Zero(), -Matrix3::Identity()), std::invalid_argument);
  EXPECT_THROW(g.AddEdge(0, 0, Pose2::Zero(), Matrix3::Identity()), std::invalid_argument);
  PoseGraphOptions bad;
  bad.max_iterations = 0;
  EXPECT_THROW(g.Optimize(bad), std::invalid_argument);
}

TEST(PoseGraph2, CovarianceOfChainGrowsLikeOdometry) {
  // Chain 0 -> 1 -> 2 with identity information, node 0 fixed: Sigma_1 = I (straight line,
  // no rotation), Sigma_2 = I + Ad(Z^-1) Ad(Z^-1)^T.
  PoseGraph2 g;
  const Pose2 z(1.0, 0.0, 0.0);
  g.AddNode(0, Pose2::Zero());
  g.AddNode(1, z);
  g.AddNode(2, Pose2(2.0, 0.0, 0.0));
  g.AddEdge(0, 1, z, Matrix3::Identity());
  g.AddEdge(1, 2, z, Matrix3::Identity());
  const auto cov = g.MarginalCovariances({1, 2});
  EXPECT_LT((cov[0] - Matrix3::Identity()).norm(), 1e-10);
  Matrix3 ad;  // Ad of Z^-1 = (-1, 0, 0): [I, (ty, -tx) = (0, 1); 0 0 1]
  ad << 1, 0, 0, 0, 1, 1, 0, 0, 1;
  const Matrix3 expected = Matrix3::Identity() + ad * ad.transpose();
  EXPECT_LT((cov[1] - expected).norm(), 1e-10) << cov[1];
}

TEST(PoseGraphIo, ErrorsNameTheLine) {
  const std::string text =
      "VERTEX_SE2 0 0 0 0\n"
      "VERTEX_SE2 1 1 0 0\n"
      "\n"
      "EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n";
  try {
    ParseGraph(text);
    FAIL() << "no error";
  } catch (const GraphParseError& e) {
    EXPECT_EQ(e.line(), 4u);
    EXPECT_NE(std::string(e.what()).find("line 4: EDGE_SE2 field 11: missing number"),
              std::string::npos)
        << e.what();
  }
  try {
    ParseGraph("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 x 0 0 0\n");
    FAIL();
  } catch (const GraphParseError& e) {
    EXPECT_EQ(e.line(), 2u);
    EXPECT_NE(std::string(e.what()).find("not an integer"), std::string::npos);
  }
  EXPECT_THROW(ParseGraph("FOO 1 2\n"), GraphParseError);
  EXPECT_THROW(ParseGraph("VERTEX_SE2 0 0 0 0 7\n"), GraphParseError);
  EXPECT_THROW(ParseGraph("VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n"),
               GraphParseError);
  EXPECT_THROW(ParseGraph("VERTEX_SE3:QUAT 1 0 0 0 0 0 0 0\n"), GraphParseError);
}

TEST(PoseGraphIo, ToroInformationOrderAndRoundTrip) {
  // TORO: I11 I12 I22 I33 I13 I23.
  const GraphFile f = ParseGraph("EDGE2 0 1 1 2 0.5 10 1 20 30 2 3\n");
  ASSERT_EQ(f.se2.edges.size(), 1u);
  Matrix3 expected;
  expected << 10, 1, 2, 1, 20, 3, 2, 3, 30;
  EXPECT_EQ(f.se2.edges[0].information, expected);
  PoseGraph2 g = BuildPoseGraph2(f, InitMode::kFile);  // no vertices: odometry
  EXPECT_LT((g.GetPose(1) - Pose2(1, 2, 0.5)).norm(), 1e-15);
  const GraphFile back = ParseGraph(FormatToro(g));
  EXPECT_EQ(back.se2.edges[0].information, expected);
  const GraphFile g2o = ParseGraph(FormatG2o(g));
  EXPECT_EQ(g2o.se2.edges[0].information, expected);
  EXPECT_EQ(g2o.fixed_ids, std::vector<std::int64_t>{0});
}

TEST(PoseGraphIo, Se3QuaternionsNormalizedAndRoundTripExact) {
  std::string line = "EDGE_SE3:QUAT 0 1 1 2 3 0 0 0 2";
  for (int r = 0; r < 6; ++r) {
    for (int c = r; c < 6; ++c) line += r == c ? " 5" : " 0.1";
  }
  const GraphFile f = ParseGraph(
      "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 2 3 0 0 "
      "0.6 0.8\n" +
      line + "\n");
  EXPECT_EQ(f.dimension, 3);
  EXPECT_DOUBLE_EQ(f.se3.edges[0].measurement.rotation.w(), 1.0);
  PoseGraph3 g = BuildPoseGraph3(f);
  const GraphFile back = ParseGraph(FormatG2o(g));
  EXPECT_EQ(back.se3.vertices[1].pose.rotation.coeffs(), g.GetPose(1).rotation.coeffs());
  EXPECT_EQ(back.se3.edges[0].information, f.se3.edges[0].information);
}

TEST(PoseGraphIo, SkipsLandmarkLinesAndCountsThem) {
  const GraphFile f = ParseGraph("VERTEX2 0 0 0 0\nBR 0 144 0.1 9 0.03 0.1\nEQUIV 1 0\n");
  EXPECT_EQ(f.skipped_tags.at("BR"), 1u);
  EXPECT_EQ(f.skipped_tags.at("EQUIV"), 1u);
}

TEST(PoseGraphIo, GtsamCovarianceIsInverted) {
  const GraphFile f = ParseGraph("EDGE2 0 1 1 0 0 4 0 0 2 0 0.5\n", GraphFormat::kGtsamGraph);
  // g2o order (zeros at 1, 2, 4): cov diag(4, 2, 0.5) -> information diag(0.25, 0.5, 2).
  EXPECT_NEAR(f.se2.edges[0].information(0, 0), 0.25, 1e-15);
  EXPECT_NEAR(f.se2.edges[0].information(1, 1), 0.5, 1e-15);
  EXPECT_NEAR(f.se2.edges[0].information(2, 2), 2.0, 1e-15);
}

}  // namespace
}  // namespace cslam
