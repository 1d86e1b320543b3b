#include "cslam/pose_graph_io.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <deque>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>
#include <unordered_map>

namespace cslam {
namespace {

// Tags that belong to landmark SLAM or bookkeeping, not to a pose graph: skipped, counted.
const std::set<std::string_view>& SkippableTags() {
  static const std::set<std::string_view> tags = {"BR",
                                                  "EQUIV",
                                                  "VERTEX_XY",
                                                  "EDGE_SE2_XY",
                                                  "LANDMARK",
                                                  "POINT2",
                                                  "EDGE_BEARING_SE2_XY",
                                                  "VERTEX_TRACKXYZ",
                                                  "EDGE_SE3_TRACKXYZ",
                                                  "PARAMS_SE3OFFSET",
                                                  "ODOMETRY_OFFSET"};
  return tags;
}

class LineReader {
 public:
  LineReader(std::string_view line, std::size_t number) : rest_(line), number_(number) {}

  std::string_view Token() {
    const auto start = rest_.find_first_not_of(" \t\r");
    if (start == std::string_view::npos) {
      rest_ = {};
      return {};
    }
    rest_.remove_prefix(start);
    const auto end = rest_.find_first_of(" \t\r");
    const std::string_view tok = rest_.substr(0, end);
    rest_.remove_prefix(end == std::string_view::npos ? rest_.size() : end);
    return tok;
  }

  std::int64_t Id(std::string_view tag, int field) {
    const std::string_view tok = Token();
    if (tok.empty()) Fail(tag, field, "missing node id");
    std::int64_t v = 0;
    const auto [ptr, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), v);
    if (ec != std::errc() || ptr != tok.data() + tok.size()) {
      Fail(tag, field, "'" + std::string(tok) + "' is not an integer node id");
    }
    return v;
  }

  double Number(std::string_view tag, int field) {
    const std::string_view tok = Token();
    if (tok.empty()) Fail(tag, field, "missing number");
    double v = 0.0;
    const char* first = tok.data();
    if (*first == '+') ++first;  // from_chars rejects a leading '+', files may have it
    const auto [ptr, ec] = std::from_chars(first, tok.data() + tok.size(), v);
    if (ec != std::errc() || ptr != tok.data() + tok.size()) {
      Fail(tag, field, "'" + std::string(tok) + "' is not a number");
    }
    if (!std::isfinite(v)) Fail(tag, field, "value is not finite");
    return v;
  }

  void End(std::string_view tag, int expected) {
    int extra = 0;
    while (!Token().empty()) ++extra;
    if (extra > 0) {
      throw GraphParseError(number_, std::string(tag) + " expects " + std::to_string(expected) +
                                         " fields after the tag, found " +
                                         std::to_string(expected + extra));
    }
  }

  [[noreturn]] void Fail(std::string_view tag, int field, const std::string& what) const {
    throw GraphParseError(number_,
                          std::string(tag) + " field " + std::to_string(field) + ": " + what);
  }

  std::size_t number() const { return number_; }

 private:
  std::string_view rest_;
  std::size_t number_;
};

Eigen::Quaterniond ReadQuaternion(LineReader& r, std::string_view tag, int field) {
  const double qx = r.Number(tag, field);
  const double qy = r.Number(tag, field + 1);
  const double qz = r.Number(tag, field + 2);
  const double qw = r.Number(tag, field + 3);
  Eigen::Quaterniond q(qw, qx, qy, qz);
  const double n = q.norm();
  if (!(n > 1e-9))
    throw GraphParseError(r.number(), std::string(tag) + ": quaternion has zero norm");
  // Leave unit quaternions bit-exact (a written file reads back identically).
  if (std::abs(n - 1.0) > 1e-15) q.coeffs() /= n;
  return q;
}

// TORO's EDGE2 information order: I11 I12 I22 I33 I13 I23.
Matrix3 ToroInformation(const double v[6]) {
  Matrix3 info;
  info << v[0], v[1], v[4], v[1], v[2], v[5], v[4], v[5], v[3];
  return info;
}

bool PositiveDefinite(const Matrix3& m) { return Eigen::LLT<Matrix3>(m).info() == Eigen::Success; }

// GTSAM's reading of six EDGE2 covariance entries: TORO order when the zero pattern is
// 'a 0 b c 0 0', g2o order otherwise. False when that covariance is not positive definite.
bool GtsamCovarianceToInformation(const double v[6], Matrix3* information) {
  Matrix3 cov;
  if (v[1] == 0.0 && v[4] == 0.0 && v[5] == 0.0) {
    cov = ToroInformation(v);
  } else {
    cov << v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5];
  }
  Eigen::LLT<Matrix3> llt(cov);
  if (llt.info() != Eigen::Success) return false;
  *information = llt.solve(Matrix3::Identity());
  return true;
}

// The six numbers of one EDGE2 line read under kAuto, kept until the whole file is seen.
struct RawEdge2 {
  std::size_t edge = 0;  // index into GraphFile::se2.edges
  std::size_t line = 0;
  double v[6] = {};
};

// kAuto's reading of EDGE2 entries, decided on the whole file (see pose_graph_io.h).
void ResolveEdge2(const std::vector<RawEdge2>& raw, GraphFile* file) {
  const RawEdge2* not_toro = nullptr;
  bool all_unit = true;
  for (const RawEdge2& r : raw) {
    const double* v = r.v;
    all_unit = all_unit && v[0] == 1.0 && v[1] == 0.0 && v[2] == 1.0 && v[3] == 1.0 &&
               v[4] == 0.0 && v[5] == 0.0;
    if (not_toro == nullptr && !PositiveDefinite(ToroInformation(v))) not_toro = &r;
  }
  if (not_toro == nullptr) {
    file->format = GraphFormat::kToro;
    file->format_note = all_unit ? "EDGE2 entries are unit matrices: read as TORO information, "
                                   "which GTSAM's covariance reading equals"
                                 : "EDGE2 entries read as TORO information: every edge's matrix "
                                   "is positive definite in TORO's order (assumed, the entries "
                                   "alone cannot rule out a GTSAM covariance file)";
    return;
  }
  for (const RawEdge2& r : raw) {
    if (!GtsamCovarianceToInformation(r.v, &file->se2.edges[r.edge].information)) {
      throw GraphParseError(r.line,
                            "EDGE2 entries are neither a positive-definite TORO information "
                            "matrix nor a GTSAM covariance");
    }
  }
  file->format = GraphFormat::kGtsamGraph;
  file->format_note = "EDGE2 entries read as GTSAM covariance: line " +
                      std::to_string(not_toro->line) +
                      " is not positive definite as TORO information";
}

// TORO 3D / GTSAM rotation: R = Rz(yaw) Ry(pitch) Rx(roll).
Eigen::Quaterniond RollPitchYaw(double roll, double pitch, double yaw) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                            Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                            Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()));
}

// x y z, then the rotation: quaternion x y z w (g2o) or roll pitch yaw (TORO 3D).
Pose3 ReadPose3(LineReader& r, std::string_view tag, int field, bool roll_pitch_yaw) {
  Eigen::Vector3d t;
  for (int k = 0; k < 3; ++k) t(k) = r.Number(tag, field + k);
  if (!roll_pitch_yaw) return Pose3(ReadQuaternion(r, tag, field + 3), t);
  const double roll = r.Number(tag, field + 3);
  const double pitch = r.Number(tag, field + 4);
  const double yaw = r.Number(tag, field + 5);
  return Pose3(RollPitchYaw(roll, pitch, yaw), t);
}

enum class Dialect { kNone, kG2o, kToro };

// Eigen vectors are not zeroed by their default constructor: identities spelled out.
Pose2 IdentityOf(const Pose2*) { return Pose2::Zero(); }
Pose3 IdentityOf(const Pose3*) { return Pose3(); }

}  // namespace

GraphParseError::GraphParseError(std::size_t line, const std::string& message)
    : std::invalid_argument("line " + std::to_string(line) + ": " + message), line_(line) {}

GraphFile ParseGraph(std::string_view text, GraphFormat format) {
  GraphFile file;
  Dialect dialect = Dialect::kNone;
  int dimension = 0;
  std::size_t dimension_line = 0;
  std::size_t line_no = 0;
  std::size_t pos = 0;
  std::vector<RawEdge2> raw_edge2;  // kAuto: EDGE2 entries, read once the file is seen

  auto require_dialect = [&](Dialect d, std::string_view tag) {
    if (format == GraphFormat::kG2o && d != Dialect::kG2o) {
      throw GraphParseError(line_no, "TORO tag " + std::string(tag) + " in a g2o file");
    }
    if ((format == GraphFormat::kToro || format == GraphFormat::kGtsamGraph) &&
        d != Dialect::kToro) {
      throw GraphParseError(line_no, "g2o tag " + std::string(tag) + " in a TORO file");
    }
    if (dialect == Dialect::kNone) dialect = d;
  };
  auto require_dimension = [&](int d, std::string_view tag) {
    if (dimension == 0) {
      dimension = d;
      dimension_line = line_no;
    } else if (dimension != d) {
      throw GraphParseError(line_no, std::string(tag) + " is " + std::to_string(d) + "D but line " +
                                         std::to_string(dimension_line) + " made this a " +
                                         std::to_string(dimension) + "D graph");
    }
  };

  while (pos <= text.size()) {
    if (pos == text.size()) break;
    std::size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view line = text.substr(pos, end - pos);
    pos = end + 1;
    ++line_no;
    LineReader r(line, line_no);
    const std::string_view tag = r.Token();
    if (tag.empty() || tag.front() == '#') continue;

    if (tag == "VERTEX_SE2" || tag == "VERTEX2") {
      require_dialect(tag == "VERTEX_SE2" ? Dialect::kG2o : Dialect::kToro, tag);
      require_dimension(2, tag);
      GraphRecords<Se2Group>::Vertex v;
      v.id = r.Id(tag, 1);
      const double x = r.Number(tag, 2);
      const double y = r.Number(tag, 3);
      const double th = r.Number(tag, 4);
      r.End(tag, 4);
      v.pose = Pose2(x, y, WrapAngle(th));
      v.line = line_no;
      file.se2.vertices.push_back(v);
    } else if (tag == "EDGE_SE2" || tag == "EDGE2") {
      const bool toro = tag == "EDGE2";
      require_dialect(toro ? Dialect::kToro : Dialect::kG2o, tag);
      require_dimension(2, tag);
      GraphRecords<Se2Group>::Edge e;
      e.from_id = r.Id(tag, 1);
      e.to_id = r.Id(tag, 2);
      const double dx = r.Number(tag, 3);
      const double dy = r.Number(tag, 4);
      const double dth = r.Number(tag, 5);
      double v[6];
      for (int k = 0; k < 6; ++k) v[k] = r.Number(tag, 6 + k);
      r.End(tag, 11);
      e.measurement = Pose2(dx, dy, WrapAngle(dth));
      if (!toro) {
        e.information << v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5];
      } else if (format == GraphFormat::kGtsamGraph) {
        if (!GtsamCovarianceToInformation(v, &e.information)) {
          throw GraphParseError(line_no, "EDGE2 covariance is not positive definite");
        }
      } else {
        e.information = ToroInformation(v);
        if (format == GraphFormat::kAuto) {
          RawEdge2 raw;
          raw.edge = file.se2.edges.size();
          raw.line = line_no;
          std::copy(v, v + 6, raw.v);
          raw_edge2.push_back(raw);
        }
      }
      e.line = line_no;
      file.se2.edges.push_back(e);
    } else if (tag == "VERTEX_SE3:QUAT" || tag == "VERTEX3") {
      const bool toro = tag == "VERTEX3";
      require_dialect(toro ? Dialect::kToro : Dialect::kG2o, tag);
      require_dimension(3, tag);
      GraphRecords<Se3Group>::Vertex v;
      v.id = r.Id(tag, 1);
      v.pose = ReadPose3(r, tag, 2, toro);
      r.End(tag, toro ? 7 : 8);
      v.line = line_no;
      file.se3.vertices.push_back(v);
    } else if (tag == "EDGE_SE3:QUAT" || tag == "EDGE3") {
      const bool toro = tag == "EDGE3";
      require_dialect(toro ? Dialect::kToro : Dialect::kG2o, tag);
      require_dimension(3, tag);
      GraphRecords<Se3Group>::Edge e;
      e.from_id = r.Id(tag, 1);
      e.to_id = r.Id(tag, 2);
      e.measurement = ReadPose3(r, tag, 3, toro);
      // g2o's order is ours, (x y z rx ry rz); EDGE3's (rx ry rz x y z) puts rotation first.
      static constexpr int kG2oOrder[6] = {0, 1, 2, 3, 4, 5};
      static constexpr int kToroOrder[6] = {3, 4, 5, 0, 1, 2};
      const int* ours = toro ? kToroOrder : kG2oOrder;
      int field = toro ? 9 : 10;
      for (int row = 0; row < 6; ++row) {
        for (int col = row; col < 6; ++col) {
          const double x = r.Number(tag, field++);
          e.information(ours[row], ours[col]) = x;
          e.information(ours[col], ours[row]) = x;
        }
      }
      r.End(tag, field - 1);
      e.line = line_no;
      file.se3.edges.push_back(e);
    } else if (tag == "FIX") {
      std::string_view tok;
      int field = 1;
      bool any = false;
      // FIX id [id ...]: fixed nodes (g2o's gauge lines).
      LineReader ids = r;
      while (!(tok = ids.Token()).empty()) {
        LineReader one(tok, line_no);
        file.fixed_ids.push_back(one.Id(tag, field++));
        any = true;
      }
      if (!any) throw GraphParseError(line_no, "FIX without a node id");
    } else if (SkippableTags().count(tag) != 0) {
      ++file.skipped_tags[std::string(tag)];
    } else {
      throw GraphParseError(line_no, "unknown tag '" + std::string(tag) + "'");
    }
  }
  file.lines = line_no;
  file.dimension = dimension == 0 ? 2 : dimension;
  if (dialect == Dialect::kG2o) file.format = GraphFormat::kG2o;
  if (dialect == Dialect::kToro) {
    file.format =
        format == GraphFormat::kGtsamGraph ? GraphFormat::kGtsamGraph : GraphFormat::kToro;
  }
  if (!raw_edge2.empty()) ResolveEdge2(raw_edge2, &file);
  return file;
}

GraphFile ReadGraphFile(const std::string& path, GraphFormat format) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument("cannot open " + path);
  std::string text;
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) throw std::invalid_argument("cannot read " + path);
  text.resize(static_cast<std::size_t>(size));
  in.seekg(0, std::ios::beg);
  in.read(text.data(), size);
  if (!in) throw std::invalid_argument("cannot read " + path);
  return ParseGraph(text, format);
}

namespace {

// Nearest symmetric positive-definite matrix: eigenvalues clamped to 1e-9 of the largest.
template <int D>
bool RepairInformation(Eigen::Matrix<double, D, D>* info) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, D, D>> eig(*info);
  const auto& values = eig.eigenvalues();
  const double largest = values.maxCoeff();
  if (!(largest > 0.0)) return false;
  const double floor = 1e-9 * largest;
  if (values.minCoeff() >= floor) return true;
  const Eigen::Matrix<double, D, 1> clamped = values.cwiseMax(floor);
  *info = eig.eigenvectors() * clamped.asDiagonal() * eig.eigenvectors().transpose();
  *info = 0.5 * (*info + info->transpose());
  return true;
}

template <class G>
PoseGraph<G> Build(const GraphRecords<G>& records, const std::vector<std::int64_t>& fixed_ids,
                   InitMode init, bool repair, std::size_t* repaired) {
  using Pose = typename G::Pose;
  std::vector<std::int64_t> ids;
  ids.reserve(records.vertices.size() + records.edges.size());
  std::unordered_map<std::int64_t, std::size_t> vertex_of;
  for (std::size_t k = 0; k < records.vertices.size(); ++k) {
    const auto& v = records.vertices[k];
    if (!vertex_of.emplace(v.id, k).second) {
      throw GraphParseError(v.line, "duplicate vertex id " + std::to_string(v.id));
    }
    ids.push_back(v.id);
  }
  for (const auto& e : records.edges) {
    ids.push_back(e.from_id);
    ids.push_back(e.to_id);
  }
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  if (ids.empty()) throw std::invalid_argument("the file has no vertices and no edges");

  if (init == InitMode::kFile && records.vertices.empty()) init = InitMode::kOdometry;
  std::unordered_map<std::int64_t, std::size_t> pos;
  for (std::size_t i = 0; i < ids.size(); ++i) pos.emplace(ids[i], i);
  std::vector<Pose> poses(ids.size());
  std::vector<char> known(ids.size(), 0);

  if (init == InitMode::kFile) {
    for (const auto& e : records.edges) {
      for (std::int64_t id : {e.from_id, e.to_id}) {
        if (vertex_of.count(id) == 0) {
          throw GraphParseError(e.line, "edge uses node " + std::to_string(id) +
                                            " which has no VERTEX line (initialize from "
                                            "odometry instead)");
        }
      }
    }
    for (const auto& v : records.vertices) {
      poses[pos.at(v.id)] = v.pose;
      known[pos.at(v.id)] = 1;
    }
  } else {
    // Adjacency for the chain and the tree: (neighbour, edge index, edge points away).
    std::vector<std::vector<std::pair<std::size_t, std::size_t>>> adj(ids.size());
    for (std::size_t k = 0; k < records.edges.size(); ++k) {
      const auto& e = records.edges[k];
      adj[pos.at(e.from_id)].emplace_back(pos.at(e.to_id), k);
      adj[pos.at(e.to_id)].emplace_back(pos.at(e.from_id), k);
    }
    auto propagate = [&](std::size_t from, std::size_t to, std::size_t k) {
      const auto& e = records.edges[k];
      const bool forward = pos.at(e.from_id) == from;
      poses[to] = forward ? Compose(poses[from], e.measurement)
                          : Compose(poses[from], Inverse(e.measurement));
      known[to] = 1;
    };
    const auto first = vertex_of.find(ids[0]);
    poses[0] = first != vertex_of.end() ? records.vertices[first->second].pose
                                        : IdentityOf(static_cast<const Pose*>(nullptr));
    known[0] = 1;
    std::deque<std::size_t> queue;
    if (init == InitMode::kOdometry) {
      // Chain consecutive ids (the first edge found between them: the odometry).
      for (std::size_t i = 1; i < ids.size(); ++i) {
        if (known[i - 1] == 0) continue;
        for (const auto& [nb, k] : adj[i - 1]) {
          if (nb == i) {
            propagate(i - 1, i, k);
            break;
          }
        }
      }
      for (std::size_t i = 0; i < ids.size(); ++i) {
        if (known[i] != 0) queue.push_back(i);
      }
    } else {
      queue.push_back(0);
    }
    // Breadth-first over every edge: completes the chain where odometry has gaps and is
    // the whole initialization for kSpanningTree.
    while (!queue.empty()) {
      const std::size_t i = queue.front();
      queue.pop_front();
      for (const auto& [nb, k] : adj[i]) {
        if (known[nb] != 0) continue;
        propagate(i, nb, k);
        queue.push_back(nb);
      }
    }
    for (std::size_t i = 0; i < ids.size(); ++i) {
      if (known[i] == 0) {
        throw std::invalid_argument("node " + std::to_string(ids[i]) +
                                    " is not connected to node " + std::to_string(ids[0]));
      }
    }
  }

  PoseGraph<G> graph;
  for (std::size_t i = 0; i < ids.size(); ++i) graph.AddNode(ids[i], poses[i]);
  if (repaired != nullptr) *repaired = 0;
  for (const auto& e : records.edges) {
    typename PoseGraph<G>::Information info = e.information;
    if (repair && Eigen::LLT<typename PoseGraph<G>::Information>(info).info() != Eigen::Success) {
      if (!RepairInformation<G::kDof>(&info)) {
        throw GraphParseError(e.line, "edge information has no positive eigenvalue");
      }
      if (repaired != nullptr) ++*repaired;
    }
    try {
      graph.AddEdge(e.from_id, e.to_id, e.measurement, info);
    } catch (const std::invalid_argument& err) {
      throw GraphParseError(e.line, err.what());
    }
  }
  if (fixed_ids.empty()) {
    graph.SetFixed(ids[0], true);
  } else {
    for (std::int64_t id : fixed_ids) {
      if (!graph.HasNode(id)) {
        throw std::invalid_argument("FIX names node " + std::to_string(id) + " not in the graph");
      }
      graph.SetFixed(id, true);
    }
  }
  return graph;
}

void Append(std::string* out, const char* fmt, double v) {
  char buf[40];
  const int n = std::snprintf(buf, sizeof(buf), fmt, v);
  out->append(buf, static_cast<std::size_t>(n));
}

void AppendNumber(std::string* out, double v) {
  out->push_back(' ');
  Append(out, "%.17g", v);
}

void AppendId(std::string* out, std::int64_t id) {
  out->push_back(' ');
  out->append(std::to_string(id));
}

void AppendFixed(std::string* out, const std::vector<std::int64_t>& ids,
                 const std::function<bool(std::int64_t)>& is_fixed) {
  for (std::int64_t id : ids) {
    if (is_fixed(id)) {
      out->append("FIX");
      AppendId(out, id);
      out->push_back('\n');
    }
  }
}

}  // namespace

PoseGraph2 BuildPoseGraph2(const GraphFile& file, InitMode init, bool repair_information,
                           std::size_t* repaired_edges) {
  if (file.dimension != 2) throw std::invalid_argument("the file holds a 3D graph");
  return Build<Se2Group>(file.se2, file.fixed_ids, init, repair_information, repaired_edges);
}

PoseGraph3 BuildPoseGraph3(const GraphFile& file, InitMode init, bool repair_information,
                           std::size_t* repaired_edges) {
  if (file.dimension != 3) throw std::invalid_argument("the file holds a 2D graph");
  return Build<Se3Group>(file.se3, file.fixed_ids, init, repair_information, repaired_edges);
}

std::string FormatG2o(const PoseGraph2& graph, bool include_inactive) {
  std::string out;
  out.reserve(graph.num_nodes() * 60 + graph.num_edges() * 200);
  for (std::int64_t id : graph.node_ids()) {
    const Pose2 p = graph.GetPose(id);
    out.append("VERTEX_SE2");
    AppendId(&out, id);
    for (int k = 0; k < 3; ++k) AppendNumber(&out, p(k));
    out.push_back('\n');
  }
  AppendFixed(&out, graph.node_ids(), [&](std::int64_t id) { return graph.IsFixed(id); });
  for (const auto& e : graph.edges()) {
    if (!e.active && !include_inactive) continue;
    out.append("EDGE_SE2");
    AppendId(&out, e.from_id);
    AppendId(&out, e.to_id);
    for (int k = 0; k < 3; ++k) AppendNumber(&out, e.measurement(k));
    for (int r = 0; r < 3; ++r) {
      for (int c = r; c < 3; ++c) AppendNumber(&out, e.information(r, c));
    }
    out.push_back('\n');
  }
  return out;
}

std::string FormatToro(const PoseGraph2& graph, bool include_inactive) {
  std::string out;
  out.reserve(graph.num_nodes() * 60 + graph.num_edges() * 200);
  for (std::int64_t id : graph.node_ids()) {
    const Pose2 p = graph.GetPose(id);
    out.append("VERTEX2");
    AppendId(&out, id);
    for (int k = 0; k < 3; ++k) AppendNumber(&out, p(k));
    out.push_back('\n');
  }
  for (const auto& e : graph.edges()) {
    if (!e.active && !include_inactive) continue;
    out.append("EDGE2");
    AppendId(&out, e.from_id);
    AppendId(&out, e.to_id);
    for (int k = 0; k < 3; ++k) AppendNumber(&out, e.measurement(k));
    const Matrix3& I = e.information;
    for (double v : {I(0, 0), I(0, 1), I(1, 1), I(2, 2), I(0, 2), I(1, 2)}) AppendNumber(&out, v);
    out.push_back('\n');
  }
  return out;
}

std::string FormatG2o(const PoseGraph3& graph, bool include_inactive) {
  std::string out;
  out.reserve(graph.num_nodes() * 150 + graph.num_edges() * 600);
  auto append_pose = [&](const Pose3& p) {
    for (int k = 0; k < 3; ++k) AppendNumber(&out, p.translation(k));
    for (double v : {p.rotation.x(), p.rotation.y(), p.rotation.z(), p.rotation.w()}) {
      AppendNumber(&out, v);
    }
  };
  for (std::int64_t id : graph.node_ids()) {
    out.append("VERTEX_SE3:QUAT");
    AppendId(&out, id);
    append_pose(graph.GetPose(id));
    out.push_back('\n');
  }
  AppendFixed(&out, graph.node_ids(), [&](std::int64_t id) { return graph.IsFixed(id); });
  for (const auto& e : graph.edges()) {
    if (!e.active && !include_inactive) continue;
    out.append("EDGE_SE3:QUAT");
    AppendId(&out, e.from_id);
    AppendId(&out, e.to_id);
    append_pose(e.measurement);
    for (int r = 0; r < 6; ++r) {
      for (int c = r; c < 6; ++c) AppendNumber(&out, e.information(r, c));
    }
    out.push_back('\n');
  }
  return out;
}

void WriteTextFile(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::invalid_argument("cannot write " + path);
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
  if (!out) throw std::invalid_argument("cannot write " + path);
}

}  // namespace cslam
