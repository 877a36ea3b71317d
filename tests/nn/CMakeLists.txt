clam_add_test(test_nn_gradients gradient_checks.cpp)
clam_add_test(test_nn_torch_reference torch_reference.cpp)
clam_add_test(test_nn_image_gradients image_gradient_checks.cpp)
clam_add_test(test_nn_image_torch_reference image_torch_reference.cpp)
clam_add_test(test_nn_image_layers image_layer_tests.cpp)
# Its own executable: it replaces the global allocation functions (tests/support/noalloc.hpp).
clam_add_test(test_nn_image_noalloc image_noalloc.cpp)
clam_add_test(test_nn_elementwise elementwise_tests.cpp)
# The register-tiled kernels (core/conv_kernels.hpp: Conv2d and the small-lhs products) with the
# project's flags, and again with -march=native where the compiler takes it (the test runs where
# it is built), so that the AVX2 / AVX-512 register tiles are checked, not only the SSE2 ones.
clam_add_test(test_nn_conv_kernels conv_kernels_tests.cpp)
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-march=native CLAM_COMPILER_HAS_MARCH_NATIVE)
if(CLAM_COMPILER_HAS_MARCH_NATIVE)
  clam_add_test(test_nn_conv_kernels_native conv_kernels_tests.cpp)
  # GCC 12 warns -Wmaybe-uninitialized inside Eigen's AVX-512 gemm_pack_lhs (a false positive).
  target_compile_options(test_nn_conv_kernels_native PRIVATE -march=native -Wno-maybe-uninitialized)
endif()
# The short-sequence attention core (nn/attention_core.hpp), likewise at both SIMD widths.
clam_add_test(test_nn_attention_core attention_core_tests.cpp)
if(CLAM_COMPILER_HAS_MARCH_NATIVE)
  clam_add_test(test_nn_attention_core_native attention_core_tests.cpp)
  target_compile_options(test_nn_attention_core_native PRIVATE -march=native -Wno-maybe-uninitialized)
endif()
# Conv2d's chunks on OpenMP threads (clam::clam never adds -fopenmp; a consumer's build may).
find_package(OpenMP COMPONENTS CXX)
if(OpenMP_CXX_FOUND)
  clam_add_test(test_nn_conv2d_threads conv2d_threads.cpp)
  target_link_libraries(test_nn_conv2d_threads PRIVATE OpenMP::OpenMP_CXX)
endif()
