# A stand-alone consumer of an *installed* clam: find_package(clam CONFIG), then clam::clam (main.cpp)
# and clam::robot (robot_main.cpp) only.
# It sets no C++ standard and no flags of its own: C++20 must come from clam::clam's usage
# requirements, and nothing else (warnings, optimisation, sanitizers) may come with it.
cmake_minimum_required(VERSION 3.20)
project(clam_consumer LANGUAGES CXX)

find_package(clam 0.1 CONFIG REQUIRED)
message(STATUS "clam_consumer: using clam ${clam_VERSION} from ${clam_DIR}")

add_executable(clam_consumer main.cpp)
target_link_libraries(clam_consumer PRIVATE clam::clam)

# The robot layer is its own target: clam::robot (clam::clam + Threads).
add_executable(clam_consumer_robot robot_main.cpp)
target_link_libraries(clam_consumer_robot PRIVATE clam::robot)
