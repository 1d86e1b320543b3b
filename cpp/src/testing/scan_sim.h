// Hand-made laser scans for the place-recognition and verification tests: a 2D world of
// wall segments, and a scanner that casts one ray per beam from a pose and returns the
// nearest hits as points in its own frame (beam order, no-echo beams left out), exactly as
// a real scan reaches ExtractScanKeypoints.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <vector>

#include "cslam/se2.h"
#include "testing/ekf_sim.h"

namespace cslam::testing {

struct Segment {
  Point2 from;
  Point2 to;
};

using World = std::vector<Segment>;

// A closed polygon's edges.
inline void AddPolygon(const std::vector<Point2>& corners, World* world) {
  for (size_t i = 0; i < corners.size(); ++i) {
    world->push_back({corners[i], corners[(i + 1) % corners.size()]});
  }
}

struct Scanner {
  double first_angle_rad = -3.14159265358979323846 / 2;
  double angle_step_rad = 3.14159265358979323846 / 180;  // 1 degree
  int beams = 181;
  double max_range_m = 20.0;
  double range_sigma_m = 0.0;
};

// A 360-degree scanner at 0.5 degree steps: every wall of a room is seen from inside it.
inline Scanner FullTurnScanner() {
  Scanner s;
  s.first_angle_rad = -3.14159265358979323846;
  s.angle_step_rad = 3.14159265358979323846 / 360;
  s.beams = 720;
  return s;
}

// Points (2xN, sensor frame) of a scan from `pose` in `world`; range noise from `noise` when
// range_sigma_m > 0.
inline Eigen::Matrix2Xd CastScan(const World& world, const Pose2& pose, const Scanner& scanner,
                                 Gaussian* noise = nullptr) {
  std::vector<Point2> hits;
  for (int k = 0; k < scanner.beams; ++k) {
    const double bearing = scanner.first_angle_rad + k * scanner.angle_step_rad;
    const Point2 dir(std::cos(pose(2) + bearing), std::sin(pose(2) + bearing));
    double best = std::numeric_limits<double>::infinity();
    for (const Segment& s : world) {
      // Solve pose + t dir = from + u (to - from), t > 0, 0 <= u <= 1.
      const Point2 e = s.to - s.from;
      const double den = dir.x() * (-e.y()) - dir.y() * (-e.x());
      if (std::abs(den) < 1e-12) continue;
      const Point2 w = s.from - pose.head<2>();
      const double t = (w.x() * (-e.y()) - w.y() * (-e.x())) / den;
      const double u = (dir.x() * w.y() - dir.y() * w.x()) / den;
      if (t > 1e-9 && u >= 0.0 && u <= 1.0) best = std::min(best, t);
    }
    if (!(best < scanner.max_range_m)) continue;
    if (scanner.range_sigma_m > 0.0 && noise != nullptr) best += scanner.range_sigma_m * (*noise)();
    hits.emplace_back(best * std::cos(bearing), best * std::sin(bearing));
  }
  Eigen::Matrix2Xd out(2, hits.size());
  for (size_t i = 0; i < hits.size(); ++i) out.col(static_cast<Eigen::Index>(i)) = hits[i];
  return out;
}

// An irregular room (no symmetry) with obstacles and pillars: every view of it is unambiguous.
inline World OfficeRoom() {
  World world;
  AddPolygon({{0, 0}, {12, 0}, {12, 3}, {14, 3}, {14, 9}, {6, 9}, {6, 7}, {0, 7}}, &world);
  AddPolygon({{4, 3}, {5, 3}, {5, 4.2}, {4, 4.2}}, &world);
  AddPolygon({{9, 5}, {10.5, 5}, {10.5, 5.8}}, &world);
  AddPolygon({{2, 5.2}, {2.8, 5.5}, {2.2, 6.1}}, &world);
  // Square pillars: convex corners seen from most of the room.
  for (const Point2& c : {Point2(2.5, 2.5), Point2(8.0, 3.3), Point2(11.0, 7.5), Point2(7.5, 5.6),
                          Point2(5.5, 1.2), Point2(10.2, 1.6), Point2(12.8, 4.6), Point2(3.6, 5.9),
                          Point2(9.3, 7.9), Point2(1.2, 3.9)}) {
    AddPolygon({c + Point2(-0.3, -0.3), c + Point2(0.3, -0.3), c + Point2(0.3, 0.3),
                c + Point2(-0.3, 0.3)},
               &world);
  }
  return world;
}

// A straight corridor 2 m wide with a door recess every `period_m` on both sides, mirror
// symmetric about x = 0 and y = 0: seen from its axis, shifted by a period or turned by
// pi it looks the same.
inline World DoorCorridor(double period_m = 3.0, int doors_each_way = 8) {
  World world;
  const double half_door = 0.5;
  const double depth = 0.6;
  for (int side = -1; side <= 1; side += 2) {
    double x = -(doors_each_way + 0.5) * period_m;
    for (int d = -doors_each_way; d <= doors_each_way; ++d) {
      const double c = d * period_m;
      const double y = side * 1.0;
      const double yd = side * (1.0 + depth);
      world.push_back({{x, y}, {c - half_door, y}});
      world.push_back({{c - half_door, y}, {c - half_door, yd}});
      world.push_back({{c - half_door, yd}, {c + half_door, yd}});
      world.push_back({{c + half_door, yd}, {c + half_door, y}});
      x = c + half_door;
    }
    world.push_back({{x, side * 1.0}, {(doors_each_way + 0.5) * period_m, side * 1.0}});
  }
  return world;
}

}  // namespace cslam::testing
