# Fuzz harnesses for the file readers (seeded mutations of the corpus in tests/fixtures/fuzz/):
# a short deterministic run here, under ASan/UBSan in scripts/test's sanitizer build too; a long
# run on demand with CLAM_FUZZ_ITERATIONS / CLAM_FUZZ_SEED (docs/architecture.md, "Where the tests
# are"); CLAM_FUZZ_WRITE_CORPUS=1 rewrites the corpus. With clang, -DCLAM_LIBFUZZER=ON also builds
# coverage-guided libFuzzer executables of the same targets.
clam_add_test(test_fuzz fuzz_checkpoint.cpp fuzz_lam_checkpoint.cpp fuzz_npy.cpp)
set_tests_properties(test_fuzz PROPERTIES LABELS fuzz)

option(CLAM_LIBFUZZER "Build libFuzzer executables of the fuzz targets (needs clang and libclang-rt-dev)" OFF)
if(CLAM_LIBFUZZER)
  foreach(target policy_checkpoint lam_checkpoint npy)
    add_executable(libfuzzer_${target} libfuzzer_main.cpp ${PROJECT_SOURCE_DIR}/tests/support/test_data_dir.cpp)
    target_link_libraries(libfuzzer_${target} PRIVATE clam::clam Threads::Threads)
    target_include_directories(libfuzzer_${target} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
    target_compile_definitions(libfuzzer_${target} PRIVATE CLAM_FUZZ_TARGET_${target} CLAM_TEST_FIXTURES_PATH="${PROJECT_SOURCE_DIR}/tests/fixtures")
    target_compile_options(libfuzzer_${target} PRIVATE -g -O1 -fsanitize=fuzzer,address,undefined)
    target_link_options(libfuzzer_${target} PRIVATE -fsanitize=fuzzer,address,undefined)
  endforeach()
endif()
