#include "cslam/loop_consistency.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>
#include <random>
#include <vector>

#include "cslam/chi_square.h"
#include "testing/jacobian_check.h"

namespace cslam {
namespace {

Matrix3 Diag(double sx, double sy, double st) {
  return Eigen::Vector3d(sx * sx, sy * sy, st * st).asDiagonal();
}

TEST(Adjoint, ConjugatesExp) {
  const Pose2 x(1.5, -2.0, 0.7);
  const Tangent2 tau(0.1, -0.2, 0.05);
  const Pose2 lhs = Compose(Compose(x, Exp(tau)), Inverse(x));
  const Pose2 rhs = Exp(Tangent2(Adjoint(x) * tau));
  EXPECT_LT((lhs - rhs).norm(), 1e-12);
}

// A straight chain along x: node j at (j, 0, 0), every edge with covariance
// diag(sx^2, sy^2, st^2). Ad(node j) = [1 0 0; 0 1 -j; 0 0 1], so each edge adds
// [sx^2 0 0; 0 sy^2 + j^2 st^2, -j st^2; 0, -j st^2, st^2] in the world frame.
TEST(OdometryChain, DriftCovarianceByHand) {
  const double sx = 0.1, sy = 0.05, st = 0.01;
  OdometryChain chain;
  for (int j = 0; j < 4; ++j) chain.Append(Pose2(1.0, 0.0, 0.0), Diag(sx, sy, st));
  ASSERT_EQ(chain.size(), 5u);
  EXPECT_LT((chain.pose(4) - Pose2(4.0, 0.0, 0.0)).norm(), 1e-12);
  // Edges ending at nodes 1 and 2: sum j = 3, sum j^2 = 5.
  Matrix3 expected;
  expected << 2 * sx * sx, 0, 0,                   //
      0, 2 * sy * sy + 5 * st * st, -3 * st * st,  //
      0, -3 * st * st, 2 * st * st;
  EXPECT_LT((chain.DriftCovariance(0, 2) - expected).norm(), 1e-15);
  EXPECT_LT((chain.DriftCovariance(2, 0) - expected).norm(), 1e-15);
  EXPECT_EQ(chain.DriftCovariance(3, 3), Matrix3::Zero());
  EXPECT_THROW(chain.DriftCovariance(0, 5), std::out_of_range);
  EXPECT_THROW(chain.Append(Pose2(1, 0, 0), -Matrix3::Identity()), std::invalid_argument);
  EXPECT_THROW(chain.Append(Pose2(NAN, 0, 0), Matrix3::Identity()), std::invalid_argument);
  EXPECT_EQ(chain.size(), 5u);  // refused input leaves the chain as it was
}

// The same chain; a closure 0 -> 4 measuring (4, 0.3, 0) says the robot came back 0.3 m to
// the left of where dead reckoning puts it: G = (4, 0.3, 0) (+) (-4, 0, 0) = (0, 0.3, 0).
// Its covariance: the drift of edges 1..4 (sum j = 10, sum j^2 = 30) plus the closure's
// noise moved to the world by Ad((4, 0.3, 0)) = [1 0 0.3; 0 1 -4; 0 0 1].
TEST(ChainConsistency, ByHand) {
  const double sx = 0.1, sy = 0.05, st = 0.01, c = 0.02;
  OdometryChain chain;
  for (int j = 0; j < 4; ++j) chain.Append(Pose2(1.0, 0.0, 0.0), Diag(sx, sy, st));
  const LoopClosure2 closure{0, 4, Pose2(4.0, 0.3, 0.0), Diag(c, c, c)};
  Matrix3 drift;
  drift << 4 * sx * sx, 0, 0,                        //
      0, 4 * sy * sy + 30 * st * st, -10 * st * st,  //
      0, -10 * st * st, 4 * st * st;
  Matrix3 ad;
  ad << 1, 0, 0.3,  //
      0, 1, -4,     //
      0, 0, 1;
  const Matrix3 cov = drift + c * c * ad * ad.transpose();
  const Consistency r = ChainConsistency(chain, closure);
  // Node 0 is the world origin: the local frame is the world frame.
  EXPECT_LT((r.error - Tangent2(0.0, 0.3, 0.0)).norm(), 1e-12);
  EXPECT_LT((r.covariance - cov).norm(), 1e-12);
  EXPECT_NEAR(r.chi2, 0.09 * cov.inverse()(1, 1), 1e-9);
}

// Two closures within the straight chain: a = 0 -> 3 and b = 1 -> 4, both exact but b
// offset by 0.2 m in y. Edges 2 and 3 lie in both intervals and cancel; edges 1 (only in a)
// and 4 (only in b) remain.
TEST(PairwiseConsistency, OneChainByHand) {
  const double sx = 0.1, sy = 0.05, st = 0.01, c = 0.02;
  OdometryChain chain;
  for (int j = 0; j < 4; ++j) chain.Append(Pose2(1.0, 0.0, 0.0), Diag(sx, sy, st));
  const LoopClosure2 a{0, 3, Pose2(3.0, 0.0, 0.0), Diag(c, c, c)};
  const LoopClosure2 b{1, 4, Pose2(3.0, 0.2, 0.0), Diag(c, c, c)};
  // G_a = I, G_b = (1,0,0)(3,0.2,0)(-4,0,0) = (0, 0.2, 0); e = Log(G_a G_b^-1) = (0,-0.2,0).
  Matrix3 drift;                                    // edges 1 and 4: sum j = 5, sum j^2 = 17
  drift << 2 * sx * sx, 0, 0,                       //
      0, 2 * sy * sy + 17 * st * st, -5 * st * st,  //
      0, -5 * st * st, 2 * st * st;
  Matrix3 ad_a, ad_b;  // Ad(T_from (+) z): (3, 0, 0) and (4, 0.2, 0)
  ad_a << 1, 0, 0, 0, 1, -3, 0, 0, 1;
  ad_b << 1, 0, 0.2, 0, 1, -4, 0, 0, 1;
  const Matrix3 cov = drift + c * c * (ad_a * ad_a.transpose() + ad_b * ad_b.transpose());
  const Consistency r = PairwiseConsistency(chain, chain, a, b);
  EXPECT_LT((r.error - Tangent2(0.0, -0.2, 0.0)).norm(), 1e-12);
  EXPECT_LT((r.covariance - cov).norm(), 1e-12);
  EXPECT_NEAR(r.chi2, 0.04 * cov.inverse()(1, 1), 1e-9);
  // Symmetric up to the frame: the same chi^2 with the roles swapped.
  EXPECT_NEAR(PairwiseConsistency(chain, chain, b, a).chi2, r.chi2, 1e-9);
}

// A curved chain with different edge covariances; the error as a function of every edge's
// and both closures' right perturbations, differentiated numerically, must give the
// analytic covariance J Sigma J^T. Closures are exact (consistent), where the first-order
// model is exact too.
struct Scene {
  std::vector<Pose2> increments;
  std::vector<Matrix3> covariances;
};

Scene CurvedScene(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Scene s;
  for (int j = 0; j < n; ++j) {
    s.increments.emplace_back(1.0 + 0.3 * u(rng), 0.2 * u(rng), 0.4 * u(rng));
    Eigen::Matrix3d a = Eigen::Matrix3d::Random() * 0.05;
    s.covariances.push_back(a * a.transpose() + Diag(0.01, 0.01, 0.003));
  }
  return s;
}

std::vector<Pose2> DeadReckon(const Scene& s, const Eigen::VectorXd& delta, const Pose2& origin) {
  std::vector<Pose2> nodes{origin};
  for (std::size_t j = 0; j < s.increments.size(); ++j) {
    const Tangent2 d = delta.segment<3>(3 * static_cast<Eigen::Index>(j));
    nodes.push_back(Compose(nodes.back(), Compose(s.increments[j], Exp(d))));
  }
  return nodes;
}

OdometryChain ChainOf(const Scene& s, const Pose2& origin) {
  OdometryChain chain(origin);
  for (std::size_t j = 0; j < s.increments.size(); ++j) {
    chain.Append(s.increments[j], s.covariances[j]);
  }
  return chain;
}

Eigen::MatrixXd BlockDiagonal(const std::vector<Matrix3>& blocks) {
  const auto n = static_cast<Eigen::Index>(blocks.size());
  Eigen::MatrixXd out = Eigen::MatrixXd::Zero(3 * n, 3 * n);
  for (Eigen::Index i = 0; i < n; ++i) out.block<3, 3>(3 * i, 3 * i) = blocks[i];
  return out;
}

TEST(PairwiseConsistency, CovarianceMatchesFiniteDifferencesOneChain) {
  const Scene s = CurvedScene(12, 3);
  const Pose2 origin(5.0, -3.0, 0.4);
  const OdometryChain chain = ChainOf(s, origin);
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(3 * 12);
  const std::vector<Pose2> nodes = DeadReckon(s, zero, origin);
  // Overlapping, nested and disjoint interval pairs all occur among these.
  const std::vector<std::pair<int, int>> spans{{1, 7}, {3, 11}, {2, 5}, {8, 12}, {9, 4}};
  const Matrix3 ca = Diag(0.03, 0.02, 0.01);
  const Matrix3 cb = Diag(0.02, 0.04, 0.02);
  for (std::size_t p = 0; p < spans.size(); ++p) {
    for (std::size_t q = 0; q < spans.size(); ++q) {
      if (p == q) continue;
      const auto [ia, ka] = spans[p];
      const auto [ib, kb] = spans[q];
      const LoopClosure2 a{static_cast<std::size_t>(ia), static_cast<std::size_t>(ka),
                           Between(nodes[ia], nodes[ka]), ca};
      const LoopClosure2 b{static_cast<std::size_t>(ib), static_cast<std::size_t>(kb),
                           Between(nodes[ib], nodes[kb]), cb};
      const Consistency r = PairwiseConsistency(chain, chain, a, b);
      EXPECT_LT(r.error.norm(), 1e-9);
      const Matrix3 to_local = Adjoint(Inverse(nodes[ia]));
      auto f = [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
        const std::vector<Pose2> n = DeadReckon(s, x.head(36), origin);
        const Pose2 za = Compose(a.measurement, Exp(Tangent2(x.segment<3>(36))));
        const Pose2 zb = Compose(b.measurement, Exp(Tangent2(x.segment<3>(39))));
        const Pose2 ga = Compose(Compose(n[ia], za), Inverse(n[ka]));
        const Pose2 gb = Compose(Compose(n[ib], zb), Inverse(n[kb]));
        return to_local * Log(Compose(ga, Inverse(gb)));
      };
      const Eigen::MatrixXd J = testing::NumericJacobian(f, Eigen::VectorXd::Zero(42), {2});
      std::vector<Matrix3> blocks = s.covariances;
      blocks.push_back(ca);
      blocks.push_back(cb);
      const Eigen::MatrixXd fd = J * BlockDiagonal(blocks) * J.transpose();
      EXPECT_LT((fd - r.covariance).norm(), 1e-6 * (1.0 + fd.norm())) << ia << ka << ib << kb;
    }
  }
}

TEST(PairwiseConsistency, CovarianceMatchesFiniteDifferencesTwoChains) {
  const Scene sa = CurvedScene(8, 5);
  const Scene sb = CurvedScene(9, 6);
  const Pose2 oa(0.0, 0.0, 0.0), ob(40.0, -25.0, 2.5);  // unrelated frames
  const OdometryChain chain_a = ChainOf(sa, oa), chain_b = ChainOf(sb, ob);
  const std::vector<Pose2> na = DeadReckon(sa, Eigen::VectorXd::Zero(24), oa);
  const std::vector<Pose2> nb = DeadReckon(sb, Eigen::VectorXd::Zero(27), ob);
  // The true transform from b's frame into a's; closures measure exactly what it implies.
  const Pose2 g(3.0, 7.0, -1.1);
  auto exact = [&](int i, int k) { return Between(na[i], Compose(g, nb[k])); };
  const LoopClosure2 a{2, 6, exact(2, 6), Diag(0.03, 0.02, 0.01)};
  const LoopClosure2 b{7, 1, exact(7, 1), Diag(0.05, 0.01, 0.02)};
  const Consistency r = PairwiseConsistency(chain_a, chain_b, a, b);
  EXPECT_LT(r.error.norm(), 1e-9);
  const Matrix3 to_local = Adjoint(Inverse(na[2]));
  auto f = [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
    const std::vector<Pose2> ma = DeadReckon(sa, x.head(24), oa);
    const std::vector<Pose2> mb = DeadReckon(sb, x.segment(24, 27), ob);
    const Pose2 za = Compose(a.measurement, Exp(Tangent2(x.segment<3>(51))));
    const Pose2 zb = Compose(b.measurement, Exp(Tangent2(x.segment<3>(54))));
    const Pose2 ga = Compose(Compose(ma[2], za), Inverse(mb[6]));
    const Pose2 gb = Compose(Compose(ma[7], zb), Inverse(mb[1]));
    return to_local * Log(Compose(ga, Inverse(gb)));
  };
  const Eigen::MatrixXd J = testing::NumericJacobian(f, Eigen::VectorXd::Zero(57), {2});
  std::vector<Matrix3> blocks = sa.covariances;
  blocks.insert(blocks.end(), sb.covariances.begin(), sb.covariances.end());
  blocks.push_back(a.covariance);
  blocks.push_back(b.covariance);
  const Eigen::MatrixXd fd = J * BlockDiagonal(blocks) * J.transpose();
  EXPECT_LT((fd - r.covariance).norm(), 1e-6 * (1.0 + fd.norm()));
}

// Monte Carlo: noisy odometry and closures drawn from their covariances give a chi^2 whose
// mean is near 3 (the dof), as the first-order model predicts for small noise.
TEST(PairwiseConsistency, Chi2IsChiSquare3UnderTheNoiseModel) {
  const Scene s = CurvedScene(30, 9);
  std::mt19937 rng(11);
  std::normal_distribution<double> n01;
  auto draw = [&](const Matrix3& c) {
    const Matrix3 l = Eigen::LLT<Matrix3>(c).matrixL();
    return Tangent2(l * Tangent2(n01(rng), n01(rng), n01(rng)));
  };
  const Pose2 origin = Pose2::Zero();
  const std::vector<Pose2> truth = DeadReckon(s, Eigen::VectorXd::Zero(90), origin);
  const Matrix3 cz = Diag(0.02, 0.02, 0.005);
  double sum = 0.0;
  int below = 0;
  const int trials = 2000;
  const double gate = ChiSquareQuantile(0.95, 3);
  for (int t = 0; t < trials; ++t) {
    // Measured = truth (+) Exp(noise), noise drawn from the covariance the chain is given.
    OdometryChain chain(origin);
    for (std::size_t j = 0; j < s.increments.size(); ++j) {
      chain.Append(Compose(s.increments[j], Exp(draw(0.01 * s.covariances[j]))),
                   0.01 * s.covariances[j]);
    }
    const LoopClosure2 a{2, 20, Compose(Between(truth[2], truth[20]), Exp(draw(cz))), cz};
    const LoopClosure2 b{5, 27, Compose(Between(truth[5], truth[27]), Exp(draw(cz))), cz};
    const double c2 = PairwiseConsistency(chain, chain, a, b).chi2;
    sum += c2;
    below += c2 <= gate;
  }
  EXPECT_NEAR(sum / trials, 3.0, 0.25);
  EXPECT_NEAR(static_cast<double>(below) / trials, 0.95, 0.02);
}

TEST(ConsistentSet, KeepsTheLargestConsistentSetAndOlderOnTies) {
  ConsistentSet set;
  EXPECT_EQ(set.Add({}), std::vector<int>{0});
  // 1 conflicts with 0: a tie, the older item stays.
  EXPECT_TRUE(set.Add({0}).empty());
  EXPECT_TRUE(set.member(0));
  EXPECT_FALSE(set.member(1));
  // 2 agrees with 1 and conflicts with 0: {1, 2} beats {0}.
  const std::vector<int> changed = set.Add({0});
  EXPECT_EQ(changed, (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(set.members(), (std::vector<int>{1, 2}));
  // An unrelated item joins at once.
  EXPECT_EQ(set.Add({}), std::vector<int>{3});
  EXPECT_THROW(set.Add({7}), std::invalid_argument);
  EXPECT_EQ(set.size(), 4);
}

// Brute force over every subset of a random graph: the search finds a largest independent
// set of the inconsistency graph, and the greedy fallback (budget 1) still returns a
// consistent one.
TEST(ConsistentSet, MatchesBruteForce) {
  std::mt19937 rng(4);
  for (int trial = 0; trial < 30; ++trial) {
    const int n = 12;
    std::bernoulli_distribution edge(0.25);
    std::vector<std::vector<int>> conflicts(n);
    ConsistentSet exact;
    ConsistentSetOptions tiny;
    tiny.max_nodes = 1;
    ConsistentSet greedy(tiny);
    for (int v = 0; v < n; ++v) {
      for (int u = 0; u < v; ++u) {
        if (edge(rng)) conflicts[v].push_back(u);
      }
      exact.Add(conflicts[v]);
      greedy.Add(conflicts[v]);
    }
    int best = 0;
    for (int mask = 0; mask < (1 << n); ++mask) {
      bool ok = true;
      for (int v = 0; v < n && ok; ++v) {
        if (!(mask >> v & 1)) continue;
        for (int u : conflicts[v]) ok = ok && !(mask >> u & 1);
      }
      if (ok) best = std::max(best, __builtin_popcount(mask));
    }
    auto independent = [&](const ConsistentSet& s) {
      for (int v : s.members()) {
        for (int u : conflicts[v]) {
          if (s.member(u)) return false;
        }
      }
      return true;
    };
    EXPECT_EQ(static_cast<int>(exact.members().size()), best) << trial;
    EXPECT_TRUE(independent(exact));
    EXPECT_TRUE(independent(greedy));
    EXPECT_LE(static_cast<int>(greedy.members().size()), best);
  }
}

TEST(PairwiseConsistencyFilter, RefusesAWrongClosureAmongTrueOnes) {
  const Scene s = CurvedScene(40, 2);
  PairwiseFilterOptions o;
  PairwiseConsistencyFilter filter(o);
  const int c = filter.AddChain();
  for (std::size_t j = 0; j < s.increments.size(); ++j) {
    filter.AddOdometry(c, s.increments[j], s.covariances[j] * 0.01);
  }
  const std::vector<Pose2> nodes = DeadReckon(s, Eigen::VectorXd::Zero(120), Pose2::Zero());
  const Matrix3 cz = Diag(0.02, 0.02, 0.005);
  auto exact = [&](std::size_t i, std::size_t k) {
    return LoopClosure2{i, k, Between(nodes[i], nodes[k]), cz};
  };
  EXPECT_EQ(filter.AddClosure(c, c, exact(2, 30)), std::vector<int>{0});
  // A wrong closure conflicts with 0 and loses the tie to the older closure.
  LoopClosure2 wrong = exact(4, 33);
  wrong.measurement = Compose(wrong.measurement, Pose2(1.5, -0.5, 0.8));
  EXPECT_TRUE(filter.AddClosure(c, c, wrong).empty());
  EXPECT_EQ(filter.AddClosure(c, c, exact(6, 36)), std::vector<int>{2});
  // Given reversed (from the newer node to the older), a true closure still agrees.
  LoopClosure2 reversed = exact(10, 38);
  reversed = LoopClosure2{38, 10, Inverse(reversed.measurement), cz};
  EXPECT_EQ(filter.AddClosure(c, c, reversed), std::vector<int>{3});
  EXPECT_TRUE(filter.accepted(0));
  EXPECT_FALSE(filter.accepted(1));
  EXPECT_EQ(filter.num_closures(), 4);
  EXPECT_EQ(filter.pairs_tested(), 6);  // 0 + 1 + 2 + 3: every earlier closure of the chain
  EXPECT_NEAR(filter.gate(), ChiSquareQuantile(0.99999, 3), 1e-12);
  EXPECT_THROW(filter.AddClosure(c, c, exact(2, 41)), std::out_of_range);
  EXPECT_THROW(filter.AddClosure(c, 1, exact(2, 3)), std::out_of_range);
  o.probability = 1.0;
  EXPECT_THROW(PairwiseConsistencyFilter{o}, std::invalid_argument);
}

}  // namespace
}  // namespace cslam
