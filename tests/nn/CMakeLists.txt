clam_add_test(test_nn_gradients gradient_checks.cpp)
clam_add_test(test_nn_torch_reference torch_reference.cpp)
clam_add_test(test_nn_image_gradients image_gradient_checks.cpp)
clam_add_test(test_nn_image_torch_reference image_torch_reference.cpp)
clam_add_test(test_nn_image_layers image_layer_tests.cpp)
# Its own executable: it replaces the global allocation functions (tests/support/noalloc.hpp).
clam_add_test(test_nn_image_noalloc image_noalloc.cpp)
clam_add_test(test_nn_elementwise elementwise_tests.cpp)
# Conv2d's chunks on OpenMP threads (clam::clam never adds -fopenmp; a consumer's build may).
find_package(OpenMP COMPONENTS CXX)
if(OpenMP_CXX_FOUND)
  clam_add_test(test_nn_conv2d_threads conv2d_threads.cpp)
  target_link_libraries(test_nn_conv2d_threads PRIVATE OpenMP::OpenMP_CXX)
endif()
