// Place recognition on 2D laser scans: local keypoints and descriptors, two global
// descriptors (HALOC hashing and a 2D Scan Context) and a keyframe database with top-k
// retrieval. Geometric verification of the candidates is in loop_verification.h.
//
// Every scan is a 2xN matrix of points in the sensor frame (x forward, y left), columns in
// beam order (the order the scanner swept them), invalid returns already removed. The beam
// order is what lets the keypoint detector walk a surface without a search structure.
//
// Keypoints are corners of the scanned outline: for each point the returns within
// `curvature_radius_m` along the scan (on both sides, without crossing a range gap) give a
// 2x2 scatter matrix; its normalized smallest eigenvalue lambda_min / (lambda_min +
// lambda_max) is 0 on a straight wall and 0.2 on a right-angled corner. Local maxima above
// a threshold (non-maximum suppression over a radius) are kept, but not at the end of a
// segment, whose position moves with the viewpoint (an occlusion edge is not a place).
//
// The local descriptor is a shape context: a log-polar histogram (rings x sectors) of the
// scan's points within `support_radius_m` of the keypoint, each point weighted by the
// surface length it stands for (half the distance to its beam neighbours, capped) so a
// wall counts the same seen from near (dense returns) or far (sparse ones). The sectors
// start at the keypoint's own orientation, the direction from the keypoint to the
// weighted centroid of its support, so the histogram turns with the scan: invariant to
// rotation, and the orientation itself is reported. Unit L2 norm.
//
// HALOC (Negre Carrasco et al. 2016, as used by Bonin-Font and Burguera 2020): p orthogonal
// unit vectors v_1..v_p in descriptor space, drawn from a seeded generator of our own (not
// std:: distributions, whose output differs between standard libraries) and orthonormalized
// by Gram-Schmidt, so every vehicle with the same seed builds the same ones. The keypoints
// are split into spatial buckets by their range from the sensor (rings: rotation invariant);
// hash entry (b, j) is the mean projection of bucket b's unit descriptors on v_j (0 for an
// empty bucket). Two hashes are compared by their L1 distance.
//
// Scan Context 2D (after Kim and Kim 2018): a polar grid around the sensor (rings x
// sectors) whose cell is 1 when a return falls in it; the distance of two contexts is the
// smallest, over column shifts (yaw), of the mean cosine distance over the sector columns
// occupied in either (a column occupied in one only counts 1). The ring key (fraction of occupied
// cells per ring) is rotation invariant and ranks candidates before the shift search.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace cslam {

// Row-major so that a row (one keypoint's descriptor) is contiguous, as numpy lays it out.
using DescriptorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct ScanKeypointOptions {
  // Curvature scale: returns within this distance of a point (along the scan) are its
  // neighbourhood, metres.
  double curvature_radius_m = 0.5;
  // A neighbourhood needs at least this many returns on each side of the point.
  int min_neighbors_per_side = 3;
  // Consecutive returns farther apart than this are on different surfaces (a range gap),
  // metres. The neighbourhood walk stops there, and a point whose neighbourhood reaches
  // less than half of curvature_radius_m on either side is at a segment end: no keypoint.
  double max_gap_m = 0.4;
  // Keypoints need a normalized smallest eigenvalue of at least this (0..0.5).
  double min_curvature = 0.06;
  // Non-maximum suppression: a keypoint is the highest curvature within this, metres.
  double nms_radius_m = 0.6;
  // At most this many keypoints (the highest curvatures), 0 = no limit.
  int max_keypoints = 64;
  // Shape context support: points within this of the keypoint, metres.
  double support_radius_m = 4.0;
  // The innermost ring ends here; rings are log-spaced out to support_radius_m, metres.
  double inner_radius_m = 0.25;
  int num_rings = 5;
  int num_sectors = 12;
  // A return stands for at most this much surface length in the histogram, metres.
  double max_point_weight_m = 0.2;

  // Throws std::invalid_argument naming the first field out of range.
  void Validate() const;
  int DescriptorSize() const { return num_rings * num_sectors; }
};

struct ScanKeypoints {
  Eigen::Matrix2Xd positions_m;     // 2xK, sensor frame
  Eigen::VectorXd orientation_rad;  // K: direction to the support's centroid, sensor frame
  Eigen::VectorXd curvature;        // K: normalized smallest eigenvalue
  Eigen::VectorXi point_index;      // K: column of the input scan
  DescriptorMatrix descriptors;     // KxD, unit rows
};

// Keypoints and their shape contexts, ordered by decreasing curvature.
// Throws std::invalid_argument on bad options or non-finite points.
ScanKeypoints ExtractScanKeypoints(const Eigen::Ref<const Eigen::Matrix2Xd>& points_m,
                                   const ScanKeypointOptions& options = {});

struct HalocOptions {
  // Number p of orthogonal projection vectors (at most the descriptor size).
  int num_projections = 16;
  // Upper edges of the range buckets (increasing), metres; the last bucket is open.
  std::vector<double> bucket_edges_m = {2.0, 4.0, 8.0};
  // Seed of the projection vectors: the same on every vehicle that compares hashes.
  std::uint64_t seed = 20160401;

  void Validate() const;
  int HashSize() const { return num_projections * (static_cast<int>(bucket_edges_m.size()) + 1); }
};

// Holds the p projection vectors for one descriptor size; hashing is then a small product.
class HalocHasher {
 public:
  // Throws std::invalid_argument on bad options or num_projections > descriptor_size.
  HalocHasher(int descriptor_size, const HalocOptions& options = {});

  // The hash of one keyframe: bucket-major (bucket b, projection j at b * p + j).
  // Throws std::invalid_argument when the descriptor width does not match.
  Eigen::VectorXf Hash(const ScanKeypoints& keypoints) const;
  Eigen::VectorXf Hash(const Eigen::Ref<const Eigen::Matrix2Xd>& positions_m,
                       const Eigen::Ref<const DescriptorMatrix>& descriptors) const;

  // D x p, orthonormal columns.
  const Eigen::MatrixXd& projections() const { return projections_; }
  const HalocOptions& options() const { return options_; }

 private:
  HalocOptions options_;
  Eigen::MatrixXd projections_;
};

// L1 distance of two hashes (sizes must match; throws std::invalid_argument).
double HalocDistance(const Eigen::Ref<const Eigen::VectorXf>& a,
                     const Eigen::Ref<const Eigen::VectorXf>& b);

struct ScanContextOptions {
  int num_rings = 20;
  int num_sectors = 60;
  // Returns beyond this are left out, metres.
  double max_range_m = 20.0;
  // Two contexts sharing fewer occupied columns than this (at the best shift) are at
  // distance 1: a few columns say nothing about a place.
  int min_common_sectors = 6;

  void Validate() const;
};

struct ScanContext {
  // num_rings x num_sectors, 0 or 1; sector s covers bearings [s, s+1) * 2 pi / num_sectors
  // from -pi.
  Eigen::MatrixXf cells;
  // num_rings: occupied fraction of each ring.
  Eigen::VectorXf ring_key;
};

ScanContext MakeScanContext(const Eigen::Ref<const Eigen::Matrix2Xd>& points_m,
                            const ScanContextOptions& options = {});

struct ScanContextMatch {
  double distance = 1.0;  // 0 (identical) .. 1
  // Columns b is shifted by to best match a: the yaw of b in a is about
  // shift * 2 pi / num_sectors.
  int shift = 0;
};

// Throws std::invalid_argument when the grids differ in size.
ScanContextMatch ScanContextDistance(const ScanContext& a, const ScanContext& b,
                                     int min_common_sectors = 6);

struct RetrievalOptions {
  // Candidates returned by a query.
  int k = 5;
  // The most recent keyframes of the database are never returned (the vehicle has just
  // been there: odometry links them already).
  int exclude_recent_keyframes = 30;
  // Neither are keyframes stamped within this of the query's stamp, ns (0 = off).
  std::int64_t exclude_window_ns = 0;
  // Scan Context only: how many ring-key neighbours get the full shift search.
  int ring_key_candidates = 20;

  void Validate() const;
};

struct PlaceCandidate {
  int index = -1;  // insertion order in the database
  std::int64_t keyframe_id = 0;
  double distance = 0.0;
  int shift = 0;  // Scan Context: best column shift; HALOC: 0
};

// Keyframe hashes in one compact float matrix (a row per keyframe); a query is a vectorized
// L1 scan over it with a partial sort, exact.
class HalocDatabase {
 public:
  HalocDatabase(int hash_size, const RetrievalOptions& options = {});

  // Throws std::invalid_argument when the hash has the wrong size or is not finite.
  void Add(std::int64_t keyframe_id, std::int64_t stamp_ns,
           const Eigen::Ref<const Eigen::VectorXf>& hash);
  // The k nearest admissible keyframes, nearest first (k < 0: options.k).
  std::vector<PlaceCandidate> Query(const Eigen::Ref<const Eigen::VectorXf>& hash,
                                    std::int64_t stamp_ns, int k = -1) const;
  // The same answer by a plain scalar loop over the keyframes: the reference the fast path
  // is measured and tested against.
  std::vector<PlaceCandidate> QueryBruteForce(const Eigen::Ref<const Eigen::VectorXf>& hash,
                                              std::int64_t stamp_ns, int k = -1) const;

  int size() const { return static_cast<int>(ids_.size()); }
  int hash_size() const { return hash_size_; }

 private:
  bool Admissible(int index, std::int64_t stamp_ns) const;

  int hash_size_;
  RetrievalOptions options_;
  std::vector<float> rows_;  // size() x hash_size_, row-major
  std::vector<std::int64_t> ids_;
  std::vector<std::int64_t> stamps_ns_;
};

// Scan Contexts with their ring keys; a query ranks the admissible keyframes by ring-key L1
// distance, then runs the shift search on the ring_key_candidates nearest only.
class ScanContextDatabase {
 public:
  explicit ScanContextDatabase(const ScanContextOptions& context_options = {},
                               const RetrievalOptions& options = {});

  void Add(std::int64_t keyframe_id, std::int64_t stamp_ns, const ScanContext& context);
  std::vector<PlaceCandidate> Query(const ScanContext& context, std::int64_t stamp_ns,
                                    int k = -1) const;
  // The shift search against every admissible keyframe (the reference).
  std::vector<PlaceCandidate> QueryBruteForce(const ScanContext& context, std::int64_t stamp_ns,
                                              int k = -1) const;

  int size() const { return static_cast<int>(ids_.size()); }

 private:
  bool Admissible(int index, std::int64_t stamp_ns) const;
  void CheckShape(const ScanContext& context) const;

  ScanContextOptions context_options_;
  RetrievalOptions options_;
  std::vector<ScanContext> contexts_;
  std::vector<float> ring_keys_;  // size() x num_rings, row-major
  std::vector<std::int64_t> ids_;
  std::vector<std::int64_t> stamps_ns_;
};

}  // namespace cslam
