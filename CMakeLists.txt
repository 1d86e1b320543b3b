# cslam-hil: the C++ core (cslam_core), its GoogleTest suite, and the Python module
# cslam_hil._core. Driven by scikit-build-core for the wheel; also builds stand-alone
# (`cmake -S . -B build/cpp`) for C++-only work.
cmake_minimum_required(VERSION 3.18)
project(cslam_hil VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CSLAM_BUILD_TESTS "Build the GoogleTest suite (run by ctest)" OFF)
option(CSLAM_BUILD_PYTHON "Build the pybind11 module cslam_hil._core" ON)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Ceres REQUIRED)

if(CSLAM_BUILD_TESTS)
  enable_testing()
endif()

add_subdirectory(cpp)
