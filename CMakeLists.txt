cmake_minimum_required(VERSION 3.20)
project(clam VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Header-only C++ library for continuous latent action models (CLAM) in robot learning")

# Tests, examples and benchmarks are on by default only when clam is the top-level project.
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(CLAM_TOP_LEVEL ON)
else()
  set(CLAM_TOP_LEVEL OFF)
endif()
option(CLAM_BUILD_TESTS "Build clam's tests" ${CLAM_TOP_LEVEL})
option(CLAM_BUILD_EXAMPLES "Build clam's examples (MuJoCo experiment, WidowX controller, CLI tools)" ${CLAM_TOP_LEVEL})
option(CLAM_BUILD_BENCHMARKS "Build clam's Google Benchmark suite" ${CLAM_TOP_LEVEL})
option(CLAM_BENCH_OPENMP "Also build each benchmark's OpenMP variant (NAME_omp); scripts/test turns it off: same sources" ON)
option(CLAM_SANITIZE "Build tests and examples with AddressSanitizer and UBSan" OFF)
option(CLAM_NATIVE "Build benchmarks and examples with -march=native (never applied to consumers)" OFF)
option(CLAM_WITH_BLAS "Also provide clam::clam_blas: clam whose large products run in OpenBLAS (EIGEN_USE_BLAS); opt-in, see docs/performance.md" OFF)
option(CLAM_WITH_HDF5 "Build clam-import (D4RL / robomimic HDF5 data sets to the .npy layout; needs libhdf5-dev), see docs/data-format.md" OFF)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(xtensor REQUIRED)

add_library(clam INTERFACE)
add_library(clam::clam ALIAS clam)
target_compile_features(clam INTERFACE cxx_std_20)
target_include_directories(clam INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(clam INTERFACE Eigen3::Eigen xtensor)

install(DIRECTORY include/clam DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS clam EXPORT clamTargets)

# clam::robot: the robot layer in include/clam/robot (Dynamixel protocol, WidowX 250 driver, the
# simulated servo bus test double), header-only like clam::clam, plus the threads its driver's
# monitor and the simulated bus run on.
find_package(Threads REQUIRED)
add_library(clam_robot INTERFACE)
add_library(clam::robot ALIAS clam_robot)
target_link_libraries(clam_robot INTERFACE clam Threads::Threads)
set_target_properties(clam_robot PROPERTIES EXPORT_NAME robot)
install(TARGETS clam_robot EXPORT clamTargets)

# Opt-in BLAS back end for consumers: link clam::clam_blas instead of clam::clam. It defines
# EIGEN_USE_BLAS (Eigen hands its float/double matrix products and matrix-vector products to the
# BLAS) and links OpenBLAS by its real library file: Debian's plain libblas.so is the slow
# reference BLAS unless the alternatives point elsewhere. clam::clam itself stays unchanged.
if(CLAM_WITH_BLAS)
  find_library(CLAM_BLAS_LIBRARY NAMES openblas libopenblas.so.0 PATH_SUFFIXES openblas-pthread openblas-openmp openblas
               DOC "OpenBLAS library used by clam::clam_blas" REQUIRED)
  add_library(clam_blas INTERFACE)
  add_library(clam::clam_blas ALIAS clam_blas)
  target_link_libraries(clam_blas INTERFACE clam ${CLAM_BLAS_LIBRARY})
  target_compile_definitions(clam_blas INTERFACE EIGEN_USE_BLAS CLAM_USE_BLAS)
  install(TARGETS clam_blas EXPORT clamTargets)
  message(STATUS "clam: clam::clam_blas uses ${CLAM_BLAS_LIBRARY}")
endif()
# clam::safetensors: clam plus nlohmann-json, for <clam/io/safetensors.hpp> and <clam/io/torch_layout.hpp>
# (PyTorch / Hugging Face weights, docs/weights.md). Provided when nlohmann-json is installed; the
# core (clam::clam) stays on Eigen and xtensor alone.
find_package(nlohmann_json 3.2 QUIET)
set(CLAM_HAVE_SAFETENSORS OFF)
if(nlohmann_json_FOUND)
  set(CLAM_HAVE_SAFETENSORS ON)
  add_library(clam_safetensors INTERFACE)
  add_library(clam::safetensors ALIAS clam_safetensors)
  target_link_libraries(clam_safetensors INTERFACE clam nlohmann_json::nlohmann_json)
  set_target_properties(clam_safetensors PROPERTIES EXPORT_NAME safetensors)
  install(TARGETS clam_safetensors EXPORT clamTargets)
elseif(CLAM_TOP_LEVEL AND (CLAM_BUILD_TESTS OR CLAM_BUILD_EXAMPLES))
  message(FATAL_ERROR "clam's tests and tools need nlohmann-json (Debian: nlohmann-json3-dev; scripts/deps installs it)")
endif()
install(EXPORT clamTargets NAMESPACE clam:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/clam)
configure_package_config_file(cmake/clamConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/clamConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/clam)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/clamConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/clamConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/clamConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/clam)

# Flags for clam's own targets only (tests, examples, benchmarks); nothing here reaches consumers.
add_library(clam_dev_flags INTERFACE)
target_compile_options(clam_dev_flags INTERFACE -Wall -Wextra -Wno-unused-parameter)
if(CLAM_SANITIZE)
  target_compile_options(clam_dev_flags INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  target_link_options(clam_dev_flags INTERFACE -fsanitize=address,undefined)
endif()
if(CLAM_NATIVE)
  target_compile_options(clam_dev_flags INTERFACE -march=native)
endif()

# Examples come before tests: tests/mujoco links the clam_mujoco library defined under examples/.
# enable_testing() comes first so that examples can register their own ctest tests.
if(CLAM_BUILD_TESTS)
  enable_testing()
  # doctest's main() compiled once for every test executable (it was one copy per test, about
  # 8 s of compiling each, minutes per build).
  find_package(doctest REQUIRED)
  add_library(clam_doctest_main STATIC tests/doctest_main.cpp tests/support/test_data_dir.cpp)
  target_link_libraries(clam_doctest_main PUBLIC doctest::doctest PRIVATE clam_dev_flags)
  target_include_directories(clam_doctest_main PRIVATE tests)
  set_source_files_properties(tests/support/test_data_dir.cpp PROPERTIES
    COMPILE_DEFINITIONS CLAM_TEST_FIXTURES_PATH="${PROJECT_SOURCE_DIR}/tests/fixtures")
endif()
if(CLAM_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
# The HDF5 importers (examples/import) are built whenever CLAM_WITH_HDF5 is on: tests/io tests them
# even where the other examples are off (the sanitizer build).
if(CLAM_WITH_HDF5)
  add_subdirectory(examples/import)
endif()
if(CLAM_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(CLAM_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
