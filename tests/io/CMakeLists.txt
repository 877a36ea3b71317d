clam_add_test(test_io checkpoint_tests.cpp)
# safetensors and the PyTorch layout (needs nlohmann-json: clam::safetensors).
clam_add_test(test_safetensors safetensors_tests.cpp)
target_link_libraries(test_safetensors PRIVATE clam::safetensors)
clam_add_test(test_torch_policy torch_policy_tests.cpp)
target_link_libraries(test_torch_policy PRIVATE clam::safetensors)
