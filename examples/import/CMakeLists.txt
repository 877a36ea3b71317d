# clam-import: D4RL and robomimic / LIBERO HDF5 data sets to the .npy layout (docs/data-format.md).
# Optional (CLAM_WITH_HDF5, needs libhdf5-dev): the library itself stays on Eigen and xtensor.
enable_language(C)  # FindHDF5 probes the C library with a C test program
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(CLI11 REQUIRED)
add_library(clam_hdf5_import INTERFACE)
target_include_directories(clam_hdf5_import INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(clam_hdf5_import INTERFACE clam::clam HDF5::HDF5)
add_executable(clam_import clam_import.cpp)
target_link_libraries(clam_import PRIVATE clam_hdf5_import clam_dev_flags CLI11::CLI11)
set_target_properties(clam_import PROPERTIES OUTPUT_NAME clam-import)
