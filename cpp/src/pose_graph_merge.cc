#include "cslam/pose_graph_merge.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <stdexcept>
#include <unordered_map>
#include <utility>

namespace cslam {
namespace {

// Two writers of the same measurement print the same digits; 1e-9 relative leaves room for
// a writer with more digits than the other without merging measurements that differ.
constexpr double kSameTolerance = 1e-9;

bool SamePose(const Pose2& a, const Pose2& b) {
  const double scale = 1.0 + a.head<2>().norm();
  return (a.head<2>() - b.head<2>()).norm() <= kSameTolerance * scale &&
         std::abs(WrapAngle(a[2] - b[2])) <= kSameTolerance;
}

bool SamePose(const Pose3& a, const Pose3& b) {
  const double scale = 1.0 + a.translation.norm();
  return (a.translation - b.translation).norm() <= kSameTolerance * scale &&
         LogSo3(a.rotation.conjugate() * b.rotation).norm() <= kSameTolerance;
}

template <class M>
bool SameMatrix(const M& a, const M& b) {
  return (a - b).cwiseAbs().maxCoeff() <= kSameTolerance * a.cwiseAbs().maxCoeff();
}

std::string At(const std::string& name, std::size_t line) {
  return name + " line " + std::to_string(line) + ": ";
}

// The GTSAM Symbol letter of an id, or 0 when its top byte is not a letter.
char SymbolLetter(std::int64_t id) {
  if (id < 0) return 0;
  const auto top = static_cast<unsigned char>(static_cast<std::uint64_t>(id) >> 56);
  const bool letter = (top >= 'a' && top <= 'z') || (top >= 'A' && top <= 'Z');
  return letter ? static_cast<char>(top) : 0;
}

struct UnionFind {
  explicit UnionFind(std::size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  std::size_t Find(std::size_t i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  }
  void Join(std::size_t a, std::size_t b) {
    a = Find(a);
    b = Find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
  }
  std::vector<std::size_t> parent;
};

const GraphRecords<Se2Group>& RecordsOf(const GraphFile& f, Se2Group) { return f.se2; }
const GraphRecords<Se3Group>& RecordsOf(const GraphFile& f, Se3Group) { return f.se3; }
GraphRecords<Se2Group>& RecordsOf(GraphFile& f, Se2Group) { return f.se2; }
GraphRecords<Se3Group>& RecordsOf(GraphFile& f, Se3Group) { return f.se3; }

template <class G>
void Merge(const std::vector<GraphFile>& files, const std::vector<std::string>& names,
           const MergeOptions& options, GraphFile* out, MergeReport* report) {
  using Information = typename GraphRecords<G>::Information;
  GraphRecords<G>& merged = RecordsOf(*out, G{});
  auto records = [&](std::size_t k) -> const GraphRecords<G>& { return RecordsOf(files[k], G{}); };

  // Vertices: the first file to write one owns it.
  struct Owner {
    std::size_t file;
    std::size_t line;
    std::size_t merged_index;
  };
  std::unordered_map<std::int64_t, Owner> owner;
  bool any_vertex = false;
  for (std::size_t k = 0; k < files.size(); ++k) {
    std::unordered_map<std::int64_t, std::size_t> seen_here;
    SessionReport& s = report->sessions[k];
    s.vertices = records(k).vertices.size();
    for (const auto& v : records(k).vertices) {
      any_vertex = true;
      const auto here = seen_here.emplace(v.id, v.line);
      if (!here.second) {
        throw std::invalid_argument(At(names[k], v.line) + "duplicate vertex " + NodeLabel(v.id) +
                                    " (first at line " + std::to_string(here.first->second) + ")");
      }
      const auto it = owner.find(v.id);
      if (it == owner.end()) {
        owner.emplace(v.id, Owner{k, v.line, merged.vertices.size()});
        merged.vertices.push_back(v);
        continue;
      }
      if (!SamePose(merged.vertices[it->second.merged_index].pose, v.pose)) {
        throw std::invalid_argument(At(names[k], v.line) + "vertex " + NodeLabel(v.id) +
                                    " differs from its pose in " + names[it->second.file] +
                                    " line " + std::to_string(it->second.line));
      }
      ++s.duplicate_vertices;
    }
    char letter = 0;
    bool one_letter = !records(k).vertices.empty();
    for (const auto& v : records(k).vertices) {
      const char l = SymbolLetter(v.id);
      if (l == 0 || (letter != 0 && l != letter)) {
        one_letter = false;
        break;
      }
      letter = l;
    }
    if (one_letter) s.key_prefix = std::string(1, letter);
  }

  // Edges: dropped when an earlier file has the same one (either direction). Within one
  // file repeated edges stay, as a single file's read keeps them.
  std::map<std::pair<std::int64_t, std::int64_t>, std::vector<std::size_t>> by_pair;
  std::vector<std::size_t> edge_file;
  for (std::size_t k = 0; k < files.size(); ++k) {
    SessionReport& s = report->sessions[k];
    s.edges = records(k).edges.size();
    for (const auto& e : records(k).edges) {
      for (std::int64_t id : {e.from_id, e.to_id}) {
        if (options.init == InitMode::kFile && any_vertex && owner.count(id) == 0) {
          throw std::invalid_argument(At(names[k], e.line) + "edge uses node " + NodeLabel(id) +
                                      " which no file has a VERTEX line for");
        }
      }
      const Information omega = 0.5 * (e.information + e.information.transpose());
      if (!options.repair_information && Eigen::LLT<Information>(omega).info() != Eigen::Success) {
        throw std::invalid_argument(At(names[k], e.line) +
                                    "edge information is not positive definite (repair it "
                                    "with repair_information)");
      }
      for (std::int64_t id : {e.from_id, e.to_id}) {
        const auto it = owner.find(id);
        if (it != owner.end() && it->second.file != k) {
          ++s.inter_session_edges;
          break;
        }
      }
      const auto key = std::minmax(e.from_id, e.to_id);
      auto& same_pair = by_pair[{key.first, key.second}];
      bool duplicate = false;
      bool conflict = false;
      for (std::size_t m : same_pair) {
        if (edge_file[m] == k) continue;
        const auto& o = merged.edges[m];
        const bool same = o.from_id == e.from_id ? SamePose(o.measurement, e.measurement) &&
                                                       SameMatrix(o.information, e.information)
                                                 : SamePose(o.measurement, Inverse(e.measurement));
        if (same) {
          duplicate = true;
          break;
        }
        conflict = true;
      }
      if (duplicate) {
        ++s.duplicate_edges;
        ++report->duplicate_edges;
        continue;
      }
      if (conflict) ++report->conflicting_edges;
      same_pair.push_back(merged.edges.size());
      edge_file.push_back(k);
      merged.edges.push_back(e);
    }
  }

  // Components over every node, vertices and edge ends alike.
  std::vector<std::int64_t> ids;
  for (const auto& v : merged.vertices) ids.push_back(v.id);
  for (const auto& e : merged.edges) {
    ids.push_back(e.from_id);
    ids.push_back(e.to_id);
  }
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  std::unordered_map<std::int64_t, std::size_t> index;
  for (std::size_t i = 0; i < ids.size(); ++i) index.emplace(ids[i], i);
  UnionFind components(ids.size());
  for (const auto& e : merged.edges) components.Join(index.at(e.from_id), index.at(e.to_id));
  for (const auto& e : merged.edges) {
    const auto a = owner.find(e.from_id);
    const auto b = owner.find(e.to_id);
    if (a != owner.end() && b != owner.end() && a->second.file != b->second.file) {
      ++report->inter_session_edges;
    }
  }
  std::vector<char> has_fixed(ids.size(), 0);
  for (std::size_t k = 0; k < files.size(); ++k) {
    for (std::int64_t id : files[k].fixed_ids) {
      const auto it = index.find(id);
      if (it == index.end()) {
        throw std::invalid_argument(names[k] + ": FIX names node " + NodeLabel(id) +
                                    " not in the graph");
      }
      if (std::find(out->fixed_ids.begin(), out->fixed_ids.end(), id) == out->fixed_ids.end()) {
        out->fixed_ids.push_back(id);
      }
      has_fixed[components.Find(it->second)] = 1;
    }
  }
  for (std::size_t i = 0; i < ids.size(); ++i) {  // ascending ids: a root's lowest id first
    const std::size_t root = components.Find(i);
    if (root == i) ++report->components;
    if (root == i && has_fixed[root] == 0) {
      out->fixed_ids.push_back(ids[i]);
      report->anchors.push_back(ids[i]);
    }
  }
  report->vertices = merged.vertices.size();
  report->edges = merged.edges.size();
}

}  // namespace

std::string NodeLabel(std::int64_t id) {
  const char letter = SymbolLetter(id);
  if (letter == 0) return std::to_string(id);
  const std::uint64_t index = static_cast<std::uint64_t>(id) & ((std::uint64_t{1} << 56) - 1);
  return std::string(1, letter) + std::to_string(index);
}

GraphFile MergeGraphFiles(const std::vector<GraphFile>& files,
                          const std::vector<std::string>& names, const MergeOptions& options,
                          MergeReport* report) {
  if (files.empty()) throw std::invalid_argument("no pose-graph files to merge");
  if (names.size() != files.size()) {
    throw std::invalid_argument("MergeGraphFiles: one name per file");
  }
  // A file without any graph line takes the others' dimension.
  int dimension = 0;
  std::size_t first = 0;
  for (std::size_t k = 0; k < files.size(); ++k) {
    const bool empty = files[k].se2.vertices.empty() && files[k].se2.edges.empty() &&
                       files[k].se3.vertices.empty() && files[k].se3.edges.empty();
    if (empty) continue;
    if (dimension == 0) {
      dimension = files[k].dimension;
      first = k;
    } else if (files[k].dimension != dimension) {
      throw std::invalid_argument(names[k] + " is a " + std::to_string(files[k].dimension) +
                                  "D graph but " + names[first] + " is " +
                                  std::to_string(dimension) + "D");
    }
  }
  if (dimension == 0) throw std::invalid_argument("the files have no vertices and no edges");
  MergeReport local;
  MergeReport& r = report != nullptr ? *report : local;
  r = MergeReport{};
  r.sessions.resize(files.size());
  for (std::size_t k = 0; k < files.size(); ++k) r.sessions[k].name = names[k];

  GraphFile out;
  out.dimension = dimension;
  out.format = files[first].format;
  for (std::size_t k = 0; k < files.size(); ++k) {
    out.lines += files[k].lines;
    for (const auto& [tag, count] : files[k].skipped_tags) out.skipped_tags[tag] += count;
    if (files[k].format != out.format && files[k].format != GraphFormat::kAuto) {
      out.format_note = "files of different dialects";
    }
    if (!files[k].format_note.empty()) {
      if (!out.format_note.empty()) out.format_note += "; ";
      out.format_note += names[k] + ": " + files[k].format_note;
    }
  }
  if (dimension == 2) {
    Merge<Se2Group>(files, names, options, &out, &r);
  } else {
    Merge<Se3Group>(files, names, options, &out, &r);
  }
  return out;
}

}  // namespace cslam
