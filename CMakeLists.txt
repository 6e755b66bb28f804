cmake_minimum_required(VERSION 3.25)
# Language C is needed because SUNDIALS' CMake config looks for OpenMP for C.
project(diffeoflow VERSION 0.1.0 LANGUAGES C CXX)

option(DIFFEOFLOW_BUILD_TESTS "Build the GoogleTest suite" ON)
option(DIFFEOFLOW_BUILD_BENCHMARKS "Build the Google Benchmark suites" ON)
option(DIFFEOFLOW_BUILD_PYTHON "Build the Python package (pybind11, numpy)" ON)
# libFuzzer targets for the file readers (fuzz/, scripts/fuzz.sh); clang only.
option(DIFFEOFLOW_BUILD_FUZZERS "Build the libFuzzer targets (needs clang)" OFF)
# Off: results are the same bits on every x86-64 CPU. On: faster kernels
# whose last bits depend on the CPU (integrators/base/simd_clones.hpp).
option(DIFFEOFLOW_FMA "Let the SIMD kernels fuse multiply-adds (x86-64-v3/v4 clones)" OFF)
set(DIFFEOFLOW_TEST_DATA "${CMAKE_SOURCE_DIR}/../shared/lasa" CACHE PATH
    "Folder with the LASA .mat files that the tests read (never committed)")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED CONFIG)
find_package(Ceres 2.1 REQUIRED CONFIG)
# LM's dense normal equations (solvers/levenberg_marquardt_solver.cpp):
# CBLAS dsyrk and LAPACK dpstrf from whatever libblas.so.3 / liblapack.so.3
# the system selects, the libraries Ceres itself calls (Generic: link
# libblas.so / liblapack.so, whose SONAMEs the alternatives resolve, never a
# vendor's library by its own name).
set(BLA_VENDOR Generic)
find_package(BLAS REQUIRED)
find_package(LAPACK REQUIRED)
find_package(SUNDIALS 6.4 REQUIRED CONFIG
             COMPONENTS cvodes nvecserial sunmatrixdense sunlinsoldense)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)
# The LASA loader checks compressed MAT variables with zlib before matio reads them.
find_package(ZLIB REQUIRED)
find_package(nlohmann_json 3.11 REQUIRED CONFIG)
find_package(CLI11 REQUIRED CONFIG)
find_package(tomlplusplus REQUIRED CONFIG)

# The code version recorded next to every result, regenerated on every build
# (cmake/write_version.cmake) into generated/diffeoflow_version.hpp.
set(DIFFEOFLOW_GENERATED_DIR ${CMAKE_BINARY_DIR}/generated)
add_custom_target(diffeoflow_version
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_SOURCE_DIR}
          -DOUTPUT=${DIFFEOFLOW_GENERATED_DIR}/diffeoflow_version.hpp
          -P ${CMAKE_SOURCE_DIR}/cmake/write_version.cmake
  BYPRODUCTS ${DIFFEOFLOW_GENERATED_DIR}/diffeoflow_version.hpp
  COMMENT "Recording the code version")

# Shared compile settings for every diffeoflow target.
add_library(diffeoflow_options INTERFACE)
# -Wno-restrict: g++ 12 reports a false -Wrestrict inside std::string
# concatenation at -O2 (GCC bug 105329). -Winvalid-pch: a precompiled header
# that the flags of a target invalidate is said, not silently skipped.
target_compile_options(diffeoflow_options INTERFACE -Wall -Wextra -Wno-restrict -Winvalid-pch)
target_include_directories(diffeoflow_options INTERFACE ${CMAKE_SOURCE_DIR} ${DIFFEOFLOW_GENERATED_DIR})
target_compile_definitions(diffeoflow_options INTERFACE DIFFEOFLOW_VERSION="${PROJECT_VERSION}")
if(DIFFEOFLOW_FMA)
  target_compile_definitions(diffeoflow_options INTERFACE DIFFEOFLOW_FMA)
endif()

# Eigen, the JSON library and the standard headers take most of each
# translation unit's compile time; they are parsed once per target instead
# (CI builds everything from scratch on two cores).
option(DIFFEOFLOW_PRECOMPILED_HEADERS "Precompile the common third-party headers" ON)
set(DIFFEOFLOW_PRECOMPILED_HEADER_LIST
  <algorithm> <cmath> <cstdint> <filesystem> <fstream> <limits> <memory> <optional>
  <random> <sstream> <stdexcept> <string> <vector>
  <Eigen/Core> <Eigen/Cholesky> <Eigen/Eigenvalues> <Eigen/LU> <nlohmann/json.hpp>)
# The libraries' settings: position-independent code when the Python
# extension module links them into a shared object, and a precompiled header
# (their own, or ARGV1's when named, or none for NONE: a one-file target
# would spend more on the header than it saves).
function(diffeoflow_library_settings target)
  if(DIFFEOFLOW_BUILD_PYTHON)
    set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  endif()
  if(NOT (ARGC GREATER 1 AND ARGV1 STREQUAL "NONE"))
    diffeoflow_precompile_headers(${target} ${ARGN})
  endif()
endfunction()

# Gives `target` its own precompiled header, or one of `ARGV1` when named
# (a target compiled with the same flags, position independence included).
function(diffeoflow_precompile_headers target)
  if(NOT DIFFEOFLOW_PRECOMPILED_HEADERS)
    return()
  endif()
  if(ARGC GREATER 1)
    target_precompile_headers(${target} REUSE_FROM ${ARGV1})
  else()
    target_precompile_headers(${target} PRIVATE ${DIFFEOFLOW_PRECOMPILED_HEADER_LIST})
  endif()
endfunction()

# Dependencies point one way: experiments -> solvers -> problems -> integrators,
# where solvers are two libraries: the ridge for linear fields, above the
# problems, and the generic LM and Adam, which see only the FitProblem interface.
add_subdirectory(integrators)
add_subdirectory(problems)
add_subdirectory(solvers)
add_subdirectory(experiments)

if(DIFFEOFLOW_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# After enable_testing(): the package's pytest suite is a test too.
if(DIFFEOFLOW_BUILD_PYTHON)
  add_subdirectory(python)
endif()

if(DIFFEOFLOW_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
