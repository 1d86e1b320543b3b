#include "cslam/place_recognition.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <stdexcept>
#include <string>

#include "validation.h"

namespace cslam {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Standard normal samples from mt19937_64 by Box-Muller written out here: the engine's output
// is fixed by the C++ standard, std::normal_distribution's is not, and the HALOC vectors
// must be the same on every vehicle.
class GaussianStream {
 public:
  explicit GaussianStream(std::uint64_t seed) : engine_(seed) {}
  double Next() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double u1 = Uniform01OpenZero();
    const double u2 = Uniform01OpenZero();
    const double radius = std::sqrt(-2.0 * std::log(u1));
    spare_ = radius * std::sin(2.0 * kPi * u2);
    has_spare_ = true;
    return radius * std::cos(2.0 * kPi * u2);
  }

 private:
  // Uniform in (0, 1]: 53 random bits.
  double Uniform01OpenZero() {
    return (static_cast<double>(engine_() >> 11) + 1.0) * (1.0 / 9007199254740992.0);
  }
  std::mt19937_64 engine_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

void RequireFinite(const Eigen::Ref<const Eigen::Matrix2Xd>& points_m) {
  Require(points_m.allFinite(), "scan points must be finite");
}

// Normalized smallest eigenvalue of a 2x2 scatter matrix: 0 for collinear points.
double NormalizedMinEigenvalue(const Eigen::Matrix2d& scatter) {
  const double trace = scatter.trace();
  if (!(trace > 0.0)) return 0.0;
  const double half_diff = 0.5 * (scatter(0, 0) - scatter(1, 1));
  const double radius = std::sqrt(half_diff * half_diff + scatter(0, 1) * scatter(0, 1));
  const double lambda_min = 0.5 * trace - radius;
  return std::max(0.0, lambda_min) / trace;
}

// Total least-squares line through columns [first, last]: a point on it and its direction.
void FitLine(const Eigen::Ref<const Eigen::Matrix2Xd>& points_m, int first, int last,
             Eigen::Vector2d* point, Eigen::Vector2d* direction) {
  const int m = last - first + 1;
  *point = points_m.middleCols(first, m).rowwise().mean();
  const Eigen::Matrix2Xd centred = points_m.middleCols(first, m).colwise() - *point;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(centred * centred.transpose());
  *direction = eig.eigenvectors().col(1);  // largest eigenvalue
}

// The corner of the two arms of a neighbourhood: the intersection of the lines fitted to the
// returns before and after the point. A return is where a beam happened to land, up to half
// a beam spacing from the corner on either side; the intersection is where the corner is,
// from any viewpoint. Falls back to the return when the arms are near parallel or the
// intersection is not near it (a rounded surface, not a corner).
Eigen::Vector2d CornerOfArms(const Eigen::Ref<const Eigen::Matrix2Xd>& points_m, int lo, int i,
                             int hi, double max_shift_m) {
  const Eigen::Vector2d p = points_m.col(i);
  Eigen::Vector2d c1, d1, c2, d2;
  FitLine(points_m, lo, i, &c1, &d1);
  FitLine(points_m, i, hi, &c2, &d2);
  const double cross = d1.x() * d2.y() - d1.y() * d2.x();
  if (std::abs(cross) < 0.2) return p;  // arms within ~12 degrees of parallel
  // c1 + s d1 = c2 + u d2.
  const Eigen::Vector2d w = c2 - c1;
  const double s = (w.x() * d2.y() - w.y() * d2.x()) / cross;
  const Eigen::Vector2d corner = c1 + s * d1;
  return (corner - p).norm() <= max_shift_m ? corner : p;
}

// The k smallest of `distance` over `candidates`, nearest first, ties by index (so the
// fast and the reference paths agree exactly on ties).
std::vector<PlaceCandidate> SmallestK(std::vector<PlaceCandidate> candidates, int k) {
  const auto less = [](const PlaceCandidate& x, const PlaceCandidate& y) {
    return x.distance < y.distance || (x.distance == y.distance && x.index < y.index);
  };
  const size_t kk = std::min(candidates.size(), static_cast<size_t>(std::max(k, 0)));
  std::partial_sort(candidates.begin(), candidates.begin() + static_cast<std::ptrdiff_t>(kk),
                    candidates.end(), less);
  candidates.resize(kk);
  return candidates;
}

}  // namespace

void ScanKeypointOptions::Validate() const {
  Require(curvature_radius_m > 0.0, "ScanKeypointOptions.curvature_radius_m must be > 0");
  Require(min_neighbors_per_side >= 1, "ScanKeypointOptions.min_neighbors_per_side must be >= 1");
  Require(max_gap_m > 0.0, "ScanKeypointOptions.max_gap_m must be > 0");
  Require(min_curvature >= 0.0 && min_curvature < 0.5,
          "ScanKeypointOptions.min_curvature must be in [0, 0.5)");
  Require(nms_radius_m >= 0.0, "ScanKeypointOptions.nms_radius_m must be >= 0");
  Require(max_keypoints >= 0, "ScanKeypointOptions.max_keypoints must be >= 0");
  Require(inner_radius_m > 0.0, "ScanKeypointOptions.inner_radius_m must be > 0");
  Require(support_radius_m > inner_radius_m,
          "ScanKeypointOptions.support_radius_m must be > inner_radius_m");
  Require(num_rings >= 2, "ScanKeypointOptions.num_rings must be >= 2");
  Require(num_sectors >= 4, "ScanKeypointOptions.num_sectors must be >= 4");
  Require(max_point_weight_m > 0.0, "ScanKeypointOptions.max_point_weight_m must be > 0");
}

ScanKeypoints ExtractScanKeypoints(const Eigen::Ref<const Eigen::Matrix2Xd>& points_m,
                                   const ScanKeypointOptions& options) {
  options.Validate();
  RequireFinite(points_m);
  const int n = static_cast<int>(points_m.cols());
  const double r = options.curvature_radius_m;

  // Candidate corners with the centroid offset of their neighbourhood (the orientation).
  struct Candidate {
    int index;
    double curvature;
    Eigen::Vector2d centroid_offset;
    int lo;
    int hi;
  };
  std::vector<Candidate> candidates;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d p = points_m.col(i);
    int lo = i;
    while (lo > 0 && (points_m.col(lo - 1) - points_m.col(lo)).norm() <= options.max_gap_m &&
           (points_m.col(lo - 1) - p).norm() <= r) {
      --lo;
    }
    int hi = i;
    while (hi + 1 < n && (points_m.col(hi + 1) - points_m.col(hi)).norm() <= options.max_gap_m &&
           (points_m.col(hi + 1) - p).norm() <= r) {
      ++hi;
    }
    if (i - lo < options.min_neighbors_per_side || hi - i < options.min_neighbors_per_side) {
      continue;
    }
    // A neighbourhood cut short on one side is a segment end: its point moves with the
    // viewpoint. Reaching half the radius on both sides means the surface goes on.
    const bool cut_low = (points_m.col(lo) - p).norm() < 0.5 * r;
    const bool cut_high = (points_m.col(hi) - p).norm() < 0.5 * r;
    if (cut_low || cut_high) continue;
    const int m = hi - lo + 1;
    const Eigen::Vector2d mean = points_m.middleCols(lo, m).rowwise().mean();
    const Eigen::Matrix2Xd centred = points_m.middleCols(lo, m).colwise() - mean;
    const double curvature = NormalizedMinEigenvalue(centred * centred.transpose());
    if (curvature < options.min_curvature) continue;
    candidates.push_back({i, curvature, mean - p, lo, hi});
  }
  std::stable_sort(
      candidates.begin(), candidates.end(),
      [](const Candidate& x, const Candidate& y) { return x.curvature > y.curvature; });
  std::vector<Candidate> kept;
  for (const Candidate& c : candidates) {
    if (options.max_keypoints > 0 && static_cast<int>(kept.size()) >= options.max_keypoints) break;
    bool suppressed = false;
    for (const Candidate& k : kept) {
      if ((points_m.col(k.index) - points_m.col(c.index)).norm() < options.nms_radius_m) {
        suppressed = true;
        break;
      }
    }
    if (!suppressed) kept.push_back(c);
  }

  // Surface length each return stands for: half of each adjacent spacing, capped so that a
  // jump to another surface counts as no more than max_point_weight_m / 2.
  Eigen::VectorXd weight(n);
  for (int j = 0; j < n; ++j) {
    const double w = options.max_point_weight_m;
    const double left = j > 0 ? std::min(w, (points_m.col(j) - points_m.col(j - 1)).norm()) : 0.0;
    const double right =
        j + 1 < n ? std::min(w, (points_m.col(j + 1) - points_m.col(j)).norm()) : 0.0;
    weight(j) = 0.5 * (left + right);
  }

  const int num_kept = static_cast<int>(kept.size());
  const int rings = options.num_rings;
  const int sectors = options.num_sectors;
  ScanKeypoints out;
  out.positions_m.resize(2, num_kept);
  out.orientation_rad.resize(num_kept);
  out.curvature.resize(num_kept);
  out.point_index.resize(num_kept);
  out.descriptors = DescriptorMatrix::Zero(num_kept, options.DescriptorSize());
  const double log_span = std::log(options.support_radius_m / options.inner_radius_m);
  const double sector_width = 2.0 * kPi / sectors;
  for (int k = 0; k < num_kept; ++k) {
    const Candidate& c = kept[static_cast<size_t>(k)];
    const Eigen::Vector2d centre =
        CornerOfArms(points_m, c.lo, c.index, c.hi, 0.5 * options.curvature_radius_m);
    // The direction from the corner to the neighbourhood's centroid bisects the arms.
    const Eigen::Vector2d offset = points_m.col(c.index) + c.centroid_offset - centre;
    const double orientation = std::atan2(offset.y(), offset.x());
    out.positions_m.col(k) = centre;
    out.orientation_rad(k) = orientation;
    out.curvature(k) = c.curvature;
    out.point_index(k) = c.index;
    auto row = out.descriptors.row(k);
    for (int j = 0; j < n; ++j) {
      const Eigen::Vector2d d = points_m.col(j) - centre;
      const double dist = d.norm();
      // The keypoint's own return has no bearing from itself.
      if (dist > options.support_radius_m || dist < 1e-9 || weight(j) <= 0.0) continue;
      int ring = 0;
      if (dist >= options.inner_radius_m) {
        ring =
            1 + static_cast<int>(std::log(dist / options.inner_radius_m) / log_span * (rings - 1));
        ring = std::min(ring, rings - 1);
      }
      // Angle from the keypoint's orientation in [0, 2 pi), spread linearly over the two
      // nearest sector centres so that a small orientation error moves weight smoothly.
      double angle = std::atan2(d.y(), d.x()) - orientation;
      angle -= 2.0 * kPi * std::floor(angle / (2.0 * kPi));
      const double s = angle / sector_width - 0.5;
      const double s0 = std::floor(s);
      const double frac = s - s0;
      const int sector0 = ((static_cast<int>(s0) % sectors) + sectors) % sectors;
      const int sector1 = (sector0 + 1) % sectors;
      row(ring * sectors + sector0) += weight(j) * (1.0 - frac);
      row(ring * sectors + sector1) += weight(j) * frac;
    }
    const double norm = row.norm();
    if (norm > 0.0) row /= norm;
  }
  return out;
}

void HalocOptions::Validate() const {
  Require(num_projections >= 1, "HalocOptions.num_projections must be >= 1");
  for (size_t i = 0; i < bucket_edges_m.size(); ++i) {
    Require(std::isfinite(bucket_edges_m[i]) && bucket_edges_m[i] > 0.0,
            "HalocOptions.bucket_edges_m must be finite and > 0");
    Require(i == 0 || bucket_edges_m[i] > bucket_edges_m[i - 1],
            "HalocOptions.bucket_edges_m must be strictly increasing");
  }
}

HalocHasher::HalocHasher(int descriptor_size, const HalocOptions& options) : options_(options) {
  options_.Validate();
  Require(descriptor_size >= 1, "HalocHasher: descriptor_size must be >= 1");
  Require(options_.num_projections <= descriptor_size,
          "HalocOptions.num_projections must be <= the descriptor size (" +
              std::to_string(descriptor_size) + ")");
  // Gaussian columns are isotropic, so Gram-Schmidt gives uniformly random orthonormal
  // directions; done twice per column to keep orthogonality to rounding level.
  GaussianStream random(options_.seed);
  projections_.resize(descriptor_size, options_.num_projections);
  for (int j = 0; j < options_.num_projections; ++j) {
    Eigen::VectorXd v(descriptor_size);
    for (int i = 0; i < descriptor_size; ++i) v(i) = random.Next();
    for (int pass = 0; pass < 2; ++pass) {
      for (int q = 0; q < j; ++q) v -= projections_.col(q).dot(v) * projections_.col(q);
    }
    projections_.col(j) = v.normalized();
  }
}

Eigen::VectorXf HalocHasher::Hash(const ScanKeypoints& keypoints) const {
  return Hash(keypoints.positions_m, keypoints.descriptors);
}

Eigen::VectorXf HalocHasher::Hash(const Eigen::Ref<const Eigen::Matrix2Xd>& positions_m,
                                  const Eigen::Ref<const DescriptorMatrix>& descriptors) const {
  Require(descriptors.cols() == projections_.rows(),
          "HALOC: descriptors have " + std::to_string(descriptors.cols()) + " columns, expected " +
              std::to_string(projections_.rows()));
  Require(positions_m.cols() == descriptors.rows(),
          "HALOC: one position per descriptor row required");
  const int p = options_.num_projections;
  const int buckets = static_cast<int>(options_.bucket_edges_m.size()) + 1;
  Eigen::MatrixXd sums = Eigen::MatrixXd::Zero(buckets, p);
  Eigen::VectorXi counts = Eigen::VectorXi::Zero(buckets);
  // Projections of the unit-normalized descriptors (the normalization makes a hash
  // independent of how a descriptor was scaled).
  for (Eigen::Index k = 0; k < descriptors.rows(); ++k) {
    const double norm = descriptors.row(k).norm();
    if (!(norm > 0.0)) continue;
    const double range = positions_m.col(k).norm();
    const int b = static_cast<int>(
        std::upper_bound(options_.bucket_edges_m.begin(), options_.bucket_edges_m.end(), range) -
        options_.bucket_edges_m.begin());
    sums.row(b) += (descriptors.row(k) / norm) * projections_;
    ++counts(b);
  }
  Eigen::VectorXf hash = Eigen::VectorXf::Zero(buckets * p);
  for (int b = 0; b < buckets; ++b) {
    if (counts(b) == 0) continue;
    for (int j = 0; j < p; ++j) {
      hash(b * p + j) = static_cast<float>(sums(b, j) / counts(b));
    }
  }
  return hash;
}

double HalocDistance(const Eigen::Ref<const Eigen::VectorXf>& a,
                     const Eigen::Ref<const Eigen::VectorXf>& b) {
  Require(a.size() == b.size(), "HalocDistance: hashes of different sizes");
  return static_cast<double>((a - b).cwiseAbs().sum());
}

void ScanContextOptions::Validate() const {
  Require(num_rings >= 1, "ScanContextOptions.num_rings must be >= 1");
  Require(num_sectors >= 4, "ScanContextOptions.num_sectors must be >= 4");
  Require(max_range_m > 0.0, "ScanContextOptions.max_range_m must be > 0");
  Require(min_common_sectors >= 1, "ScanContextOptions.min_common_sectors must be >= 1");
}

ScanContext MakeScanContext(const Eigen::Ref<const Eigen::Matrix2Xd>& points_m,
                            const ScanContextOptions& options) {
  options.Validate();
  RequireFinite(points_m);
  ScanContext context;
  context.cells = Eigen::MatrixXf::Zero(options.num_rings, options.num_sectors);
  for (Eigen::Index i = 0; i < points_m.cols(); ++i) {
    const double range = points_m.col(i).norm();
    if (range >= options.max_range_m) continue;
    const int ring = std::min(options.num_rings - 1,
                              static_cast<int>(range / options.max_range_m * options.num_rings));
    const double bearing = std::atan2(points_m(1, i), points_m(0, i));
    const int sector =
        std::min(options.num_sectors - 1,
                 static_cast<int>((bearing + kPi) / (2.0 * kPi) * options.num_sectors));
    context.cells(ring, sector) = 1.0f;
  }
  context.ring_key = context.cells.rowwise().mean();
  return context;
}

ScanContextMatch ScanContextDistance(const ScanContext& a, const ScanContext& b,
                                     int min_common_sectors) {
  Require(a.cells.rows() == b.cells.rows() && a.cells.cols() == b.cells.cols(),
          "ScanContextDistance: grids of different sizes");
  const int sectors = static_cast<int>(a.cells.cols());
  const Eigen::VectorXf norm_a = a.cells.colwise().norm();
  const Eigen::VectorXf norm_b = b.cells.colwise().norm();
  // Gram matrix of columns: dots(i, j) = a_i . b_j, one product for all shifts.
  const Eigen::MatrixXf dots = a.cells.transpose() * b.cells;
  ScanContextMatch best;
  for (int shift = 0; shift < sectors; ++shift) {
    // A column occupied in one context only counts as distance 1: without it, a shift that
    // overlaps a few columns of a partial field of view (a 180-degree scanner) wins by luck.
    double sum = 0.0;
    int common = 0;
    int either = 0;
    for (int c = 0; c < sectors; ++c) {
      const int cb = ((c - shift) % sectors + sectors) % sectors;
      const bool in_a = norm_a(c) > 0.0f;
      const bool in_b = norm_b(cb) > 0.0f;
      if (!in_a && !in_b) continue;
      ++either;
      if (in_a && in_b) {
        sum += 1.0 - dots(c, cb) / (norm_a(c) * norm_b(cb));
        ++common;
      } else {
        sum += 1.0;
      }
    }
    if (common < min_common_sectors) continue;
    const double distance = sum / either;
    if (distance < best.distance) {
      best.distance = distance;
      best.shift = shift <= sectors / 2 ? shift : shift - sectors;
    }
  }
  return best;
}

void RetrievalOptions::Validate() const {
  Require(k >= 1, "RetrievalOptions.k must be >= 1");
  Require(exclude_recent_keyframes >= 0, "RetrievalOptions.exclude_recent_keyframes must be >= 0");
  Require(exclude_window_ns >= 0, "RetrievalOptions.exclude_window_ns must be >= 0");
  Require(ring_key_candidates >= 1, "RetrievalOptions.ring_key_candidates must be >= 1");
}

HalocDatabase::HalocDatabase(int hash_size, const RetrievalOptions& options)
    : hash_size_(hash_size), options_(options) {
  Require(hash_size >= 1, "HalocDatabase: hash_size must be >= 1");
  options_.Validate();
}

void HalocDatabase::Add(std::int64_t keyframe_id, std::int64_t stamp_ns,
                        const Eigen::Ref<const Eigen::VectorXf>& hash) {
  Require(hash.size() == hash_size_, "HalocDatabase.Add: hash of size " +
                                         std::to_string(hash.size()) + ", expected " +
                                         std::to_string(hash_size_));
  Require(hash.allFinite(), "HalocDatabase.Add: hash must be finite");
  rows_.insert(rows_.end(), hash.data(), hash.data() + hash_size_);
  ids_.push_back(keyframe_id);
  stamps_ns_.push_back(stamp_ns);
}

bool HalocDatabase::Admissible(int index, std::int64_t stamp_ns) const {
  if (index >= size() - options_.exclude_recent_keyframes) return false;
  if (options_.exclude_window_ns > 0) {
    const std::int64_t dt = stamps_ns_[static_cast<size_t>(index)] - stamp_ns;
    if (dt > -options_.exclude_window_ns && dt < options_.exclude_window_ns) return false;
  }
  return true;
}

std::vector<PlaceCandidate> HalocDatabase::Query(const Eigen::Ref<const Eigen::VectorXf>& hash,
                                                 std::int64_t stamp_ns, int k) const {
  Require(hash.size() == hash_size_, "HalocDatabase.Query: hash of the wrong size");
  const int searched = std::max(0, size() - options_.exclude_recent_keyframes);
  if (searched == 0) return {};
  using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMatrix> rows(rows_.data(), searched, hash_size_);
  const Eigen::RowVectorXf q = hash.transpose();
  const Eigen::VectorXf distances = (rows.rowwise() - q).cwiseAbs().rowwise().sum();
  std::vector<PlaceCandidate> candidates;
  candidates.reserve(static_cast<size_t>(searched));
  for (int i = 0; i < searched; ++i) {
    if (!Admissible(i, stamp_ns)) continue;
    candidates.push_back({i, ids_[static_cast<size_t>(i)], distances(i), 0});
  }
  return SmallestK(std::move(candidates), k < 0 ? options_.k : k);
}

std::vector<PlaceCandidate> HalocDatabase::QueryBruteForce(
    const Eigen::Ref<const Eigen::VectorXf>& hash, std::int64_t stamp_ns, int k) const {
  Require(hash.size() == hash_size_, "HalocDatabase.QueryBruteForce: hash of the wrong size");
  std::vector<PlaceCandidate> candidates;
  for (int i = 0; i < size(); ++i) {
    if (!Admissible(i, stamp_ns)) continue;
    float sum = 0.0f;
    for (int d = 0; d < hash_size_; ++d) {
      sum += std::abs(
          rows_[static_cast<size_t>(i) * static_cast<size_t>(hash_size_) + static_cast<size_t>(d)] -
          hash(d));
    }
    candidates.push_back({i, ids_[static_cast<size_t>(i)], sum, 0});
  }
  return SmallestK(std::move(candidates), k < 0 ? options_.k : k);
}

ScanContextDatabase::ScanContextDatabase(const ScanContextOptions& context_options,
                                         const RetrievalOptions& options)
    : context_options_(context_options), options_(options) {
  context_options_.Validate();
  options_.Validate();
}

void ScanContextDatabase::CheckShape(const ScanContext& context) const {
  Require(context.cells.rows() == context_options_.num_rings &&
              context.cells.cols() == context_options_.num_sectors &&
              context.ring_key.size() == context_options_.num_rings,
          "ScanContextDatabase: context of the wrong shape");
}

void ScanContextDatabase::Add(std::int64_t keyframe_id, std::int64_t stamp_ns,
                              const ScanContext& context) {
  CheckShape(context);
  Require(context.cells.allFinite(), "ScanContextDatabase.Add: context must be finite");
  contexts_.push_back(context);
  ring_keys_.insert(ring_keys_.end(), context.ring_key.data(),
                    context.ring_key.data() + context.ring_key.size());
  ids_.push_back(keyframe_id);
  stamps_ns_.push_back(stamp_ns);
}

bool ScanContextDatabase::Admissible(int index, std::int64_t stamp_ns) const {
  if (index >= size() - options_.exclude_recent_keyframes) return false;
  if (options_.exclude_window_ns > 0) {
    const std::int64_t dt = stamps_ns_[static_cast<size_t>(index)] - stamp_ns;
    if (dt > -options_.exclude_window_ns && dt < options_.exclude_window_ns) return false;
  }
  return true;
}

std::vector<PlaceCandidate> ScanContextDatabase::Query(const ScanContext& context,
                                                       std::int64_t stamp_ns, int k) const {
  CheckShape(context);
  const int searched = std::max(0, size() - options_.exclude_recent_keyframes);
  if (searched == 0) return {};
  const int rings = context_options_.num_rings;
  using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMatrix> keys(ring_keys_.data(), searched, rings);
  const Eigen::RowVectorXf q = context.ring_key.transpose();
  const Eigen::VectorXf key_distances = (keys.rowwise() - q).cwiseAbs().rowwise().sum();
  std::vector<PlaceCandidate> by_key;
  by_key.reserve(static_cast<size_t>(searched));
  for (int i = 0; i < searched; ++i) {
    if (!Admissible(i, stamp_ns)) continue;
    by_key.push_back({i, ids_[static_cast<size_t>(i)], key_distances(i), 0});
  }
  by_key = SmallestK(std::move(by_key), options_.ring_key_candidates);
  for (PlaceCandidate& c : by_key) {
    const ScanContextMatch match = ScanContextDistance(
        context, contexts_[static_cast<size_t>(c.index)], context_options_.min_common_sectors);
    c.distance = match.distance;
    c.shift = match.shift;
  }
  return SmallestK(std::move(by_key), k < 0 ? options_.k : k);
}

std::vector<PlaceCandidate> ScanContextDatabase::QueryBruteForce(const ScanContext& context,
                                                                 std::int64_t stamp_ns,
                                                                 int k) const {
  CheckShape(context);
  std::vector<PlaceCandidate> candidates;
  for (int i = 0; i < size(); ++i) {
    if (!Admissible(i, stamp_ns)) continue;
    const ScanContextMatch match = ScanContextDistance(context, contexts_[static_cast<size_t>(i)],
                                                       context_options_.min_common_sectors);
    candidates.push_back({i, ids_[static_cast<size_t>(i)], match.distance, match.shift});
  }
  return SmallestK(std::move(candidates), k < 0 ? options_.k : k);
}

}  // namespace cslam
