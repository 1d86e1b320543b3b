// Pose-graph files: g2o (VERTEX_SE2, EDGE_SE2, VERTEX_SE3:QUAT, EDGE_SE3:QUAT, FIX) and TORO
// (VERTEX2, EDGE2, VERTEX3, EDGE3), read into plain records (pure parsing) and turned into a
// PoseGraph.
//
// Information layouts (upper triangles, row by row unless said):
//   EDGE_SE2  i j dx dy dth  I11 I12 I13 I22 I23 I33
//   EDGE2     i j dx dy dth  I11 I12 I22 I33 I13 I23          (TORO's order)
//   EDGE_SE3:QUAT i j x y z qx qy qz qw  21 entries, order (x y z rx ry rz)
//   EDGE3     i j x y z roll pitch yaw  21 entries, order (rx ry rz x y z)
// EDGE3 and VERTEX3 are read as GTSAM reads them (its sphere2500 and sphere_smallnoise
// files): R = Rz(yaw) Ry(pitch) Rx(roll), and the 21 entries an information matrix with
// the rotation block first, GTSAM's tangent order.
// GTSAM's own 2D files use the EDGE2 tag with six COVARIANCE entries, their order guessed
// from the zero pattern (GraphFormat::kGtsamGraph reads them so). Under kAuto the content
// decides: EDGE2 entries are TORO information when every edge's matrix is positive definite
// in TORO's order, else GTSAM covariance when every edge's is in GTSAM's reading (as
// 'a 0 0 b 0 c', g2o-ordered variances, which TORO's order makes singular); GraphFile
// says which reading was used and why.
// Quaternions are stored x y z w and are normalized on reading.
// Lines of landmark or bookkeeping tags that a pose graph has no use for (BR, EQUIV,
// VERTEX_XY, EDGE_SE2_XY, ...) are counted and skipped; any other unknown tag is an error.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "cslam/pose_graph.h"

namespace cslam {

enum class GraphFormat {
  kAuto,        // g2o or TORO, told apart by the tags themselves
  kG2o,         // only g2o tags accepted
  kToro,        // only TORO tags accepted (EDGE2 carries information)
  kGtsamGraph,  // TORO tags whose EDGE2 carries covariance (GTSAM's example files)
};

// A malformed line. what() = "line N: <what is wrong>"; line() = N (1-based).
class GraphParseError : public std::invalid_argument {
 public:
  GraphParseError(std::size_t line, const std::string& message);
  std::size_t line() const { return line_; }

 private:
  std::size_t line_;
};

template <class Group>
struct GraphRecords {
  using Pose = typename Group::Pose;
  using Information = typename PoseGraph<Group>::Information;
  struct Vertex {
    std::int64_t id = 0;
    Pose pose;
    std::size_t line = 0;
  };
  struct Edge {
    std::int64_t from_id = 0;
    std::int64_t to_id = 0;
    Pose measurement;
    Information information;
    std::size_t line = 0;
  };
  std::vector<Vertex> vertices;
  std::vector<Edge> edges;
};

struct GraphFile {
  int dimension = 2;  // 2: se2 holds the graph; 3: se3 does
  // The dialect the file was read in (kG2o, kToro or kGtsamGraph; kAuto for an empty file)
  // and, for TORO files, how the EDGE2 entries were read and why.
  GraphFormat format = GraphFormat::kAuto;
  std::string format_note;
  GraphRecords<Se2Group> se2;
  GraphRecords<Se3Group> se3;
  std::vector<std::int64_t> fixed_ids;              // from FIX lines
  std::map<std::string, std::size_t> skipped_tags;  // tag -> number of lines skipped
  std::size_t lines = 0;                            // lines read
};

// Parses a whole file's text. Throws GraphParseError naming the first malformed line.
GraphFile ParseGraph(std::string_view text, GraphFormat format = GraphFormat::kAuto);
// Reads and parses a file; throws std::invalid_argument if it cannot be read.
GraphFile ReadGraphFile(const std::string& path, GraphFormat format = GraphFormat::kAuto);

enum class InitMode {
  kFile,          // VERTEX poses; a file without any VERTEX line falls back to kOdometry
  kOdometry,      // compose edges between consecutive ids from the first id at identity
  kSpanningTree,  // breadth-first tree over all edges from the first id (fewest hops)
};

// Builds the graph: nodes in ascending id order, the FIX nodes (else the lowest id) fixed.
// Throws std::invalid_argument (naming the file line) for an edge with a non-positive-
// definite information, a node without VERTEX line under kFile, or a node unreachable
// from the first one under kOdometry / kSpanningTree.
// repair_information replaces an information matrix that is not positive definite (some
// published files have indefinite ones, e.g. cubicle.g2o) by the nearest one with
// eigenvalues clamped to 1e-9 of the largest, counting them in *repaired_edges.
PoseGraph2 BuildPoseGraph2(const GraphFile& file, InitMode init = InitMode::kFile,
                           bool repair_information = false, std::size_t* repaired_edges = nullptr);
PoseGraph3 BuildPoseGraph3(const GraphFile& file, InitMode init = InitMode::kFile,
                           bool repair_information = false, std::size_t* repaired_edges = nullptr);

// Text of the graph (current poses, active edges unless include_inactive) with 17
// significant digits, so reading it back gives the same doubles.
std::string FormatG2o(const PoseGraph2& graph, bool include_inactive = false);
std::string FormatG2o(const PoseGraph3& graph, bool include_inactive = false);
std::string FormatToro(const PoseGraph2& graph, bool include_inactive = false);
// Writes text to path; throws std::invalid_argument if the file cannot be written.
void WriteTextFile(const std::string& path, const std::string& text);

}  // namespace cslam
