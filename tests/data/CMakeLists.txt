clam_add_test(test_data datasets.cpp)
clam_add_test(test_data_frames frames.cpp)
