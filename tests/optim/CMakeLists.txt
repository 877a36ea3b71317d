clam_add_test(test_optim optim_tests.cpp)
# The OpenMP paths of the training sweeps: serially here, threaded in test_parallel_omp.
clam_add_test(test_parallel parallel_tests.cpp)
find_package(OpenMP COMPONENTS CXX)
if(OpenMP_CXX_FOUND)
  clam_add_test(test_parallel_omp parallel_tests.cpp)
  target_link_libraries(test_parallel_omp PRIVATE OpenMP::OpenMP_CXX)
endif()
