clam_add_test(test_io checkpoint_tests.cpp)
# safetensors and the PyTorch layout (needs nlohmann-json: clam::safetensors).
clam_add_test(test_safetensors safetensors_tests.cpp)
target_link_libraries(test_safetensors PRIVATE clam::safetensors)
clam_add_test(test_torch_policy torch_policy_tests.cpp)
target_link_libraries(test_torch_policy PRIVATE clam::safetensors)
# The HDF5 importers of clam-import (CLAM_WITH_HDF5), on files the test writes with the HDF5 C API.
if(TARGET clam_hdf5_import)
  clam_add_test(test_hdf5_import hdf5_import_tests.cpp)
  target_link_libraries(test_hdf5_import PRIVATE clam_hdf5_import)
endif()
