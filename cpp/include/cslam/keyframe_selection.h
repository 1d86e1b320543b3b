// Keyframe selection for the graph-SLAM front end: a scan becomes a keyframe when the robot
// has moved or turned enough since the last keyframe, or when too much time has passed
// (so a robot standing still still refreshes its keyframe, e.g. after a long stop).
#pragma once

#include "cslam/se2.h"

namespace cslam {

struct KeyframeOptions {
  double min_distance_m = 0.3;   // travel since the last keyframe that makes a new one (> 0)
  double min_rotation_rad = 0.2;  // ... or turn (> 0)
  double max_interval_s = 10.0;  // ... or elapsed time (> 0)
  void validate() const;         // throws std::invalid_argument naming the bad field
};

class KeyframeSelector {
 public:
  explicit KeyframeSelector(const KeyframeOptions& options = {});
  // True if the scan at `pose` (any fixed frame: odometry or the tracked estimate) and time
  // `t_s` is a keyframe; the first scan always is. A keyframe becomes the new reference.
  bool Offer(const Pose2& pose, double t_s);
  int num_keyframes() const { return count_; }

 private:
  KeyframeOptions options_;
  Pose2 last_pose_ = Pose2::Zero();
  double last_t_s_ = 0.0;
  int count_ = 0;
};

}  // namespace cslam
