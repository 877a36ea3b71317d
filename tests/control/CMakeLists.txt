clam_add_test(test_control_runtime_policy runtime_policy.cpp)
clam_add_test(test_control_image_policy image_policy.cpp)
# The same guarantee in an OpenMP build, where Eigen threads its products (clam::clam itself never
# adds -fopenmp; a controller's build may).
find_package(OpenMP COMPONENTS CXX)
if(OpenMP_CXX_FOUND)
  clam_add_test(test_control_image_policy_threads image_policy_threads.cpp)
  target_link_libraries(test_control_image_policy_threads PRIVATE OpenMP::OpenMP_CXX)
endif()
