# The paper's experiment on MuJoCo: clam-experiment (Table 1 and the ablations).
find_package(Threads REQUIRED)
add_executable(clam_experiment experiment_main.cpp)
set_target_properties(clam_experiment PROPERTIES OUTPUT_NAME clam-experiment)
target_link_libraries(clam_experiment PRIVATE clam_mujoco clam::clam clam_examples_common clam_dev_flags Threads::Threads)
target_include_directories(clam_experiment PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/examples)

# A tiny end-to-end run (seconds of training): data generation, two methods, evaluation, outputs.
if(CLAM_BUILD_TESTS)
  add_test(NAME experiment_tiny_end_to_end
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tiny_run.sh $<TARGET_FILE:clam_experiment> ${CMAKE_CURRENT_BINARY_DIR}/tiny)
  # The same on 64x64 camera frames (--obs images); skipped (77) where EGL is missing.
  add_test(NAME experiment_images_tiny_end_to_end
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tiny_images.sh $<TARGET_FILE:clam_experiment> ${CMAKE_CURRENT_BINARY_DIR}/tiny-images)
  set_tests_properties(experiment_images_tiny_end_to_end PROPERTIES SKIP_RETURN_CODE 77)
endif()

# The experiment's helpers: the coverage measurement (coverage.hpp) on hand-made sets and the
# sweep's choice (sweep.hpp).
if(CLAM_BUILD_TESTS)
  find_package(doctest REQUIRED)
  if(TARGET clam_doctest_main)  # doctest's main compiled once for all tests, where the top level has it
    add_executable(test_experiment_coverage coverage_tests.cpp sweep_tests.cpp)
    target_link_libraries(test_experiment_coverage PRIVATE clam_doctest_main)
  else()
    add_executable(test_experiment_coverage coverage_tests.cpp sweep_tests.cpp ${PROJECT_SOURCE_DIR}/tests/doctest_main.cpp)
  endif()
  target_include_directories(test_experiment_coverage PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(test_experiment_coverage PRIVATE clam::clam clam_dev_flags doctest::doctest)
  add_test(NAME experiment_coverage COMMAND test_experiment_coverage)
endif()
