#include "bindings.h"

PYBIND11_MODULE(_core, m) {
  m.doc() = "cslam-hil C++ core (private: import cslam_hil.core instead).";
  cslam::bindings::BindBuildInfo(m);
  cslam::bindings::BindSe2(m);
  cslam::bindings::BindLaserFeatures(m);
  cslam::bindings::BindSubmapFusion(m);
  cslam::bindings::BindEkfSlam(m);
  cslam::bindings::BindPoseGraph(m);
  cslam::bindings::BindPlaceRecognition(m);
  cslam::bindings::BindScanMatching(m);
  cslam::bindings::BindBatchSmoother(m);
  cslam::bindings::BindLoopConsistency(m);
}
