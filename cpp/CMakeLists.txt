# The core library: every cpp/src/*.cc that is not a *_test.cc. Public headers in
# cpp/include/cslam include Eigen and the standard library only; Ceres stays PRIVATE.
file(GLOB CSLAM_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
list(FILTER CSLAM_CORE_SOURCES EXCLUDE REGEX ".*_test\\.cc$")

add_library(cslam_core STATIC ${CSLAM_CORE_SOURCES})
set_target_properties(cslam_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(cslam_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# CHOLMOD's supernodal factorization, most of a 3D pose-graph solve, runs in the BLAS and
# LAPACK (dgemm, dsyrk, dtrsm, dpotrf). Debian's Ceres links ATLAS's libf77blas directly, so
# those symbols bind to ATLAS whatever the libblas.so.3 alternative says. The dynamic loader
# binds them to the first library of the module's breadth-first dependency list that defines
# them: linking OpenBLAS ahead of Ceres (kept even under --as-needed) makes it that library,
# with no LD_PRELOAD. doctor reports which library serves dgemm_ (build_info.cc).
option(CSLAM_USE_OPENBLAS "Bind CHOLMOD's BLAS and LAPACK to OpenBLAS when installed" ON)
set(CSLAM_BLAS_FIRST "")
if(CSLAM_USE_OPENBLAS)
  find_library(CSLAM_OPENBLAS_LIBRARY NAMES openblas libopenblas.so.0)
  if(CSLAM_OPENBLAS_LIBRARY)
    message(STATUS "cslam: CHOLMOD's BLAS/LAPACK bound to ${CSLAM_OPENBLAS_LIBRARY}")
    set(CSLAM_BLAS_FIRST -Wl,--push-state,--no-as-needed ${CSLAM_OPENBLAS_LIBRARY}
                         -Wl,--pop-state)
  else()
    message(STATUS "cslam: OpenBLAS not found (libopenblas0-pthread): CHOLMOD uses Ceres' BLAS")
  endif()
endif()
# CHOLMOD itself: the pose-graph solver analyses its node graph for a fill-reducing ordering.
find_path(CSLAM_CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CSLAM_CHOLMOD_LIBRARY NAMES cholmod REQUIRED)
target_include_directories(cslam_core SYSTEM PRIVATE ${CSLAM_CHOLMOD_INCLUDE_DIR})
target_link_libraries(cslam_core PUBLIC Eigen3::Eigen
                      PRIVATE ${CSLAM_BLAS_FIRST} Ceres::ceres ${CSLAM_CHOLMOD_LIBRARY})
target_compile_options(cslam_core PRIVATE -Wall -Wextra)
target_compile_definitions(cslam_core PRIVATE CSLAM_VERSION="${PROJECT_VERSION}")
# CHOLMOD runs OpenMP threads inside its factorization; the pose-graph solver sets their
# number from its options (and restores it), which needs the OpenMP runtime API.
find_package(OpenMP COMPONENTS CXX)
if(OpenMP_CXX_FOUND)
  target_link_libraries(cslam_core PRIVATE OpenMP::OpenMP_CXX)
  target_compile_definitions(cslam_core PRIVATE CSLAM_HAVE_OPENMP=1)
endif()

if(CSLAM_BUILD_TESTS)
  find_package(GTest REQUIRED)
  # One executable per cpp/src/foo_test.cc, registered with ctest by gtest_discover_tests.
  file(GLOB CSLAM_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*_test.cc)
  include(GoogleTest)
  foreach(test_source ${CSLAM_TEST_SOURCES})
    get_filename_component(test_name ${test_source} NAME_WE)
    add_executable(${test_name} ${test_source})
    target_include_directories(${test_name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
    target_link_libraries(${test_name} PRIVATE cslam_core Ceres::ceres GTest::gtest GTest::gtest_main)
    # The tests' own code is small arithmetic around calls into cslam_core (built -O3); most
    # of their compile time is template instantiation and optimization of Eigen and gtest
    # code that runs once, so they are optimized less.
    target_compile_options(${test_name} PRIVATE -Wall -Wextra -O1)
    gtest_discover_tests(${test_name} DISCOVERY_TIMEOUT 60)
  endforeach()
endif()

if(CSLAM_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB CSLAM_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bindings/*.cc)
  pybind11_add_module(_core MODULE ${CSLAM_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE cslam_core)
  target_compile_options(_core PRIVATE -Wall -Wextra)
  install(TARGETS _core LIBRARY DESTINATION cslam_hil)
endif()
