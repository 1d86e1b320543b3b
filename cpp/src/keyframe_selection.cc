#include "cslam/keyframe_selection.h"

#include <cmath>
#include <stdexcept>

namespace cslam {

void KeyframeOptions::validate() const {
  if (!(min_distance_m > 0.0)) throw std::invalid_argument("min_distance_m must be > 0");
  if (!(min_rotation_rad > 0.0)) throw std::invalid_argument("min_rotation_rad must be > 0");
  if (!(max_interval_s > 0.0)) throw std::invalid_argument("max_interval_s must be > 0");
}

KeyframeSelector::KeyframeSelector(const KeyframeOptions& options) : options_(options) {
  options_.validate();
}

bool KeyframeSelector::Offer(const Pose2& pose, double t_s) {
  if (!pose.allFinite() || !std::isfinite(t_s)) {
    throw std::invalid_argument("KeyframeSelector::Offer: non-finite pose or time");
  }
  bool take = count_ == 0;
  if (!take) {
    const Pose2 d = Between(last_pose_, pose);
    take = d.head<2>().norm() >= options_.min_distance_m ||
           std::abs(d(2)) >= options_.min_rotation_rad || t_s - last_t_s_ >= options_.max_interval_s;
  }
  if (take) {
    last_pose_ = pose;
    last_t_s_ = t_s;
    ++count_;
  }
  return take;
}

}  // namespace cslam
