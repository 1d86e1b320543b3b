// The only C++ that sees pybind11. Each binding file defines one Bind* function that
// module.cc calls; bindings stay thin (conversion only) and private (cslam_hil._core).
#pragma once

#include <pybind11/pybind11.h>

namespace cslam::bindings {

void BindBatchSmoother(pybind11::module_& m);
void BindBuildInfo(pybind11::module_& m);
void BindLaserFeatures(pybind11::module_& m);
void BindSe2(pybind11::module_& m);
void BindSubmapFusion(pybind11::module_& m);
void BindEkfSlam(pybind11::module_& m);
void BindPoseGraph(pybind11::module_& m);
void BindPlaceRecognition(pybind11::module_& m);
void BindScanMatching(pybind11::module_& m);
void BindLoopConsistency(pybind11::module_& m);

}  // namespace cslam::bindings
