// Sessions merged from several files: duplicates of inter-session edges dropped (either
// direction), conflicting measurements kept, vertex conflicts and bad lines named by file,
// one anchor per component.
#include "cslam/pose_graph_merge.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>

namespace cslam {
namespace {

constexpr std::int64_t kA = std::int64_t{'a'} << 56;
constexpr std::int64_t kB = std::int64_t{'b'} << 56;

std::string Id(std::int64_t id) { return std::to_string(id); }

std::string Vertex(std::int64_t id, double x) {
  return "VERTEX_SE2 " + Id(id) + " " + std::to_string(x) + " 0 0\n";
}

std::string Edge(std::int64_t from, std::int64_t to, const std::string& z,
                 const std::string& info = "1 0 0 1 0 1") {
  return "EDGE_SE2 " + Id(from) + " " + Id(to) + " " + z + " " + info + "\n";
}

TEST(PoseGraphMerge, InterSessionEdgesWrittenTwiceAreKeptOnce) {
  const std::string a =
      Vertex(kA, 0) + Vertex(kA + 1, 1) + Edge(kA, kA + 1, "1 0 0") + Edge(kA + 1, kB, "0 1 0");
  const std::string b =
      Vertex(kB, 1) + Vertex(kB + 1, 2) + Edge(kB, kB + 1, "1 0 0") + Edge(kA + 1, kB, "0 1 0");
  MergeReport report;
  const GraphFile merged =
      MergeGraphFiles({ParseGraph(a), ParseGraph(b)}, {"a.g2o", "b.g2o"}, MergeOptions{}, &report);
  EXPECT_EQ(merged.se2.vertices.size(), 4u);
  EXPECT_EQ(merged.se2.edges.size(), 3u);
  EXPECT_EQ(report.duplicate_edges, 1u);
  EXPECT_EQ(report.sessions[1].duplicate_edges, 1u);
  EXPECT_EQ(report.sessions[0].inter_session_edges, 1u);
  EXPECT_EQ(report.sessions[1].inter_session_edges, 1u);
  EXPECT_EQ(report.inter_session_edges, 1u);
  EXPECT_EQ(report.sessions[0].key_prefix, "a");
  EXPECT_EQ(report.sessions[1].key_prefix, "b");
  EXPECT_EQ(report.components, 1u);
  EXPECT_EQ(merged.fixed_ids, std::vector<std::int64_t>{kA});
  const PoseGraph2 g = BuildPoseGraph2(merged);
  EXPECT_EQ(g.num_edges(), 3u);
}

TEST(PoseGraphMerge, ReversedDuplicateIsDroppedAndDifferentMeasurementKept) {
  const std::string a = Vertex(kA, 0) + Edge(kA, kB, "1 2 0.5");
  // b writes the same closure from its side: the inverse of (1, 2, 0.5).
  const Pose2 inv = Inverse(Pose2(1, 2, 0.5));
  char z[128];
  std::snprintf(z, sizeof z, "%.17g %.17g %.17g", inv[0], inv[1], inv[2]);
  const std::string b = Vertex(kB, 1) + Edge(kB, kA, z) + Edge(kA, kB, "1 2.5 0.5");
  MergeReport report;
  const GraphFile merged =
      MergeGraphFiles({ParseGraph(a), ParseGraph(b)}, {"a", "b"}, MergeOptions{}, &report);
  EXPECT_EQ(report.duplicate_edges, 1u);
  EXPECT_EQ(report.conflicting_edges, 1u);
  ASSERT_EQ(merged.se2.edges.size(), 2u);
  EXPECT_DOUBLE_EQ(merged.se2.edges[1].measurement[1], 2.5);
}

TEST(PoseGraphMerge, DisconnectedSessionsEachGetAnAnchor) {
  const std::string a = Vertex(kA, 0) + Vertex(kA + 1, 1) + Edge(kA, kA + 1, "1 0 0");
  const std::string b = Vertex(kB + 3, 5) + Vertex(kB + 4, 6) + Edge(kB + 3, kB + 4, "1 0 0");
  MergeReport report;
  const GraphFile merged =
      MergeGraphFiles({ParseGraph(a), ParseGraph(b)}, {"a", "b"}, MergeOptions{}, &report);
  EXPECT_EQ(report.components, 2u);
  EXPECT_EQ(report.anchors, (std::vector<std::int64_t>{kA, kB + 3}));
  const PoseGraph2 g = BuildPoseGraph2(merged);
  EXPECT_TRUE(g.IsFixed(kA));
  EXPECT_TRUE(g.IsFixed(kB + 3));
  EXPECT_FALSE(g.IsFixed(kB + 4));
}

TEST(PoseGraphMerge, BadInputNamesTheFileAndLine) {
  auto message = [](const std::string& a, const std::string& b, MergeOptions o = {}) {
    try {
      MergeGraphFiles({ParseGraph(a), ParseGraph(b)}, {"one.g2o", "two.g2o"}, o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  // The same vertex at two poses.
  EXPECT_EQ(message(Vertex(kA, 0), "\n" + Vertex(kA, 0.5)),
            "two.g2o line 2: vertex a0 differs from its pose in one.g2o line 1");
  // A vertex twice in one file.
  EXPECT_EQ(message(Vertex(kA, 0) + Vertex(kA, 0), Vertex(kB, 0)),
            "one.g2o line 2: duplicate vertex a0 (first at line 1)");
  // An edge to a node no file has.
  EXPECT_EQ(message(Vertex(kA, 0), Vertex(kB, 0) + Edge(kB, kB + 7, "1 0 0")),
            "two.g2o line 2: edge uses node b7 which no file has a VERTEX line for");
  MergeOptions odometry;
  odometry.init = InitMode::kOdometry;
  EXPECT_EQ(message(Vertex(kA, 0), Vertex(kB, 0) + Edge(kB, kB + 7, "1 0 0"), odometry),
            "no error");
  // An indefinite information matrix, unless repaired.
  const std::string bad =
      Vertex(kB, 0) + Vertex(kB + 1, 0) + Edge(kB, kB + 1, "1 0 0", "1 2 0 1 0 1");
  EXPECT_EQ(message(Vertex(kA, 0), bad),
            "two.g2o line 3: edge information is not positive definite (repair it with "
            "repair_information)");
  MergeOptions repair;
  repair.repair_information = true;
  EXPECT_EQ(message(Vertex(kA, 0), bad, repair), "no error");
  // Dimensions.
  EXPECT_EQ(message(Vertex(kA, 0), "VERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n"),
            "two.g2o is a 3D graph but one.g2o is 2D");
  EXPECT_THROW(MergeGraphFiles({}, {}), std::invalid_argument);
}

TEST(PoseGraphMerge, NodeLabelsReadGtsamSymbols) {
  EXPECT_EQ(NodeLabel(kA + 12), "a12");
  EXPECT_EQ(NodeLabel((std::int64_t{'Z'} << 56) + 3), "Z3");
  EXPECT_EQ(NodeLabel(42), "42");
  EXPECT_EQ(NodeLabel(-1), "-1");
}

}  // namespace
}  // namespace cslam
