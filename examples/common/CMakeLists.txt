# Code the example tools share (include as "common/<header>"): the command-line front end
# (tool_main.hpp, CLI11), PNG files (png.hpp, libpng), the chart canvas and the line chart.
# Examples only: no header in include/ needs these libraries.
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json 3 CONFIG REQUIRED)
find_package(PNG REQUIRED)
add_library(clam_examples_common INTERFACE)
target_include_directories(clam_examples_common INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(clam_examples_common INTERFACE CLI11::CLI11 nlohmann_json::nlohmann_json PNG::PNG)
