# A consumer that vendors clam with add_subdirectory (no install step) and uses clam::clam.
# Configure with -DCLAM_SOURCE_DIR=<clam source tree>; see run.sh next to this file.
cmake_minimum_required(VERSION 3.20)
project(clam_consumer_subdir LANGUAGES CXX)

set(CLAM_SOURCE_DIR "" CACHE PATH "clam source tree to add as a subdirectory")
if(NOT EXISTS "${CLAM_SOURCE_DIR}/CMakeLists.txt")
  message(FATAL_ERROR "set CLAM_SOURCE_DIR to the clam source tree (got '${CLAM_SOURCE_DIR}')")
endif()
add_subdirectory(${CLAM_SOURCE_DIR} clam)

# As a subproject, clam must not build its tests, examples or benchmarks by default.
foreach(opt CLAM_BUILD_TESTS CLAM_BUILD_EXAMPLES CLAM_BUILD_BENCHMARKS)
  if(${opt})
    message(FATAL_ERROR "${opt} is ON although clam is not the top-level project")
  endif()
endforeach()
if(TARGET test_nn_gradients OR TARGET test_core)
  message(FATAL_ERROR "clam's test targets were added to a consumer build")
endif()

add_executable(clam_consumer_subdir ${CMAKE_CURRENT_SOURCE_DIR}/../consumer/main.cpp)
target_link_libraries(clam_consumer_subdir PRIVATE clam::clam)
add_executable(clam_consumer_subdir_robot ${CMAKE_CURRENT_SOURCE_DIR}/../consumer/robot_main.cpp)
target_link_libraries(clam_consumer_subdir_robot PRIVATE clam::robot)
