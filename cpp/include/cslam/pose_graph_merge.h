// Several pose-graph files read as sessions of one graph: the per-robot files of a fleet
// (each robot's poses and the inter-robot loop closures it measured), or the same boat's
// graphs of different days whose node ids do not collide.
//
// Node ids must be globally unique across the sessions; GTSAM's Symbol keys
// ((letter << 56) | index, one letter per robot) are the usual way, and NodeLabel prints
// them as "a12". An inter-session edge is typically written in both sessions' files: an
// edge equal to one read from an earlier file (same ordered pair, measurement and
// information within 1e-9 relative; or the reversed pair with the inverse measurement)
// is dropped as a duplicate. Two files that measure the same pair differently keep both
// edges (two measurements, counted as conflicting). A vertex written in several files
// must carry the same pose in each (else an error), and is kept once.
//
// The merged graph may fall apart into components (sessions no closure links yet): the
// lowest id of every component without a FIX node is fixed, so each stays in its own
// session's frame instead of floating.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "cslam/pose_graph_io.h"

namespace cslam {

struct SessionReport {
  std::string name;                     // as given (a path, usually)
  std::string key_prefix;               // the Symbol letter shared by all its vertices, else ""
  std::size_t vertices = 0;             // VERTEX lines of the file
  std::size_t duplicate_vertices = 0;   // ... also in an earlier file (same pose), kept once
  std::size_t edges = 0;                // EDGE lines of the file
  std::size_t inter_session_edges = 0;  // edges with an end among another file's vertices
  std::size_t duplicate_edges = 0;      // edges dropped as already read from an earlier file
};

struct MergeReport {
  std::vector<SessionReport> sessions;  // one per file, in the order given
  std::size_t vertices = 0;             // merged
  std::size_t edges = 0;                // merged
  std::size_t duplicate_edges = 0;      // dropped, over all files
  std::size_t conflicting_edges = 0;    // same pair measured differently in two files
  std::size_t inter_session_edges = 0;  // merged edges joining two sessions' vertices
  std::size_t components = 0;           // connected components of the merged graph
  std::vector<std::int64_t> anchors;    // fixed by the merge: each FIX-less component's lowest id
};

struct MergeOptions {
  // As BuildPoseGraph will be called: under kFile an edge whose node has no VERTEX line in
  // any file is an error here, where the file can be named.
  InitMode init = InitMode::kFile;
  // As BuildPoseGraph's: when false an information matrix that is not positive definite is
  // an error here, naming its file and line.
  bool repair_information = false;
};

// Merges parsed files (same dimension) into one, ready for BuildPoseGraph2/3 with the same
// init and repair_information; names label the files in errors and in the report. Throws
// std::invalid_argument "NAME line N: ..." for a vertex whose pose differs between files,
// a vertex repeated within one file, an edge to a node without VERTEX line (kFile) or an
// information matrix that is not positive definite (unless repaired); and for no files,
// names and files of different counts, or files of different dimensions.
GraphFile MergeGraphFiles(const std::vector<GraphFile>& files,
                          const std::vector<std::string>& names, const MergeOptions& options = {},
                          MergeReport* report = nullptr);

// "a12" for a GTSAM Symbol key whose top byte is a letter, else the decimal id.
std::string NodeLabel(std::int64_t id);

}  // namespace cslam
