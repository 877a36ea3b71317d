# WidowX controller example (GitHub issue 5): a saved CLAM run-time policy driving the WidowX 250
# driver on the simulated servo bus, on real hardware, or on the MuJoCo arm (docs/widowx.md).
#   clam-widowx-controller    the controller (backends sim | serial always; mujoco with clam_mujoco)
#   clam-widowx-demo-policy   collects MuJoCo data, trains clam-mlp, writes policy.ckpt (clam_mujoco only)
# Both tools parse their command line with CLI11 (Debian: libcli11-dev).
find_package(CLI11 CONFIG REQUIRED)

set(CLAM_WIDOWX_INCLUDE ${CMAKE_CURRENT_SOURCE_DIR}/include)

# The MuJoCo arm behind RobotInterface, only where the MuJoCo examples are built.
if(TARGET clam_mujoco)
  add_library(clam_widowx_mujoco STATIC src/mujoco_widowx.cpp)
  target_include_directories(clam_widowx_mujoco PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(clam_widowx_mujoco PUBLIC clam_mujoco clam::robot PRIVATE clam_dev_flags)
  target_compile_definitions(clam_widowx_mujoco PUBLIC CLAM_WIDOWX_HAVE_MUJOCO=1)
endif()

add_executable(clam_widowx_controller controller_main.cpp)
set_target_properties(clam_widowx_controller PROPERTIES OUTPUT_NAME clam-widowx-controller)
target_include_directories(clam_widowx_controller PRIVATE ${CLAM_WIDOWX_INCLUDE})
target_link_libraries(clam_widowx_controller PRIVATE clam::robot CLI11::CLI11 clam_dev_flags)
if(TARGET clam_widowx_mujoco)
  target_link_libraries(clam_widowx_controller PRIVATE clam_widowx_mujoco)
  add_executable(clam_widowx_demo_policy demo_policy_main.cpp)
  set_target_properties(clam_widowx_demo_policy PROPERTIES OUTPUT_NAME clam-widowx-demo-policy)
  target_include_directories(clam_widowx_demo_policy PRIVATE ${CLAM_WIDOWX_INCLUDE})
  target_link_libraries(clam_widowx_demo_policy PRIVATE clam_widowx_mujoco CLI11::CLI11 clam_dev_flags)
endif()

# Tests live here rather than under tests/ (they need the example's targets). Registering them:
# examples/ is configured before the top level calls enable_testing(), and ctest only descends
# into directories with testing enabled, so add_test() here would never be seen by ctest. The
# add_test() calls are therefore deferred to the end of the top-level directory (CMake >= 3.19).
# `ctest -L widowx` runs them all (about 15 s; the controller cases need the demo-policy one).
if(CLAM_BUILD_TESTS)
  find_package(doctest REQUIRED)
  set(WX_TEST_DIR ${CMAKE_CURRENT_BINARY_DIR}/test-output)

  # In-process: the dry-run preview equals what the real driver sends (simulated servo bus).
  add_executable(test_widowx_preview tests/test_preview_sim.cpp)
  target_include_directories(test_widowx_preview PRIVATE ${CLAM_WIDOWX_INCLUDE})
  target_link_libraries(test_widowx_preview PRIVATE clam::robot clam_dev_flags clam_doctest_main)

  # The controller executable end to end (subprocesses: exit codes, messages, goal logs).
  add_executable(test_widowx_controller tests/test_controller.cpp)
  target_include_directories(test_widowx_controller PRIVATE ${CLAM_WIDOWX_INCLUDE})
  target_link_libraries(test_widowx_controller PRIVATE clam::robot clam_dev_flags clam_doctest_main)
  target_compile_definitions(test_widowx_controller PRIVATE
    WX_CONTROLLER="$<TARGET_FILE:clam_widowx_controller>" WX_TEST_DIR="${WX_TEST_DIR}")
  add_dependencies(test_widowx_controller clam_widowx_controller)

  set(WX_CASES sim dry_run_sim mismatch signal faults)
  if(TARGET clam_widowx_mujoco)
    # In-process: the MuJoCo arm's kinematics, observation, action convention and limits.
    add_executable(test_widowx_mujoco tests/test_mujoco_widowx.cpp)
    target_include_directories(test_widowx_mujoco PRIVATE ${CLAM_WIDOWX_INCLUDE})
    target_link_libraries(test_widowx_mujoco PRIVATE clam_widowx_mujoco clam_dev_flags clam_doctest_main)
    target_compile_definitions(test_widowx_controller PRIVATE WX_HAVE_MUJOCO=1 WX_DEMO_POLICY="${WX_TEST_DIR}/demo/policy.ckpt")
    add_dependencies(test_widowx_controller clam_widowx_demo_policy)
    list(APPEND WX_CASES mujoco dry_run_mujoco)
  endif()

  set_property(GLOBAL PROPERTY CLAM_WIDOWX_TEST_DIR "${WX_TEST_DIR}")
  set_property(GLOBAL PROPERTY CLAM_WIDOWX_CASES "${WX_CASES}")
  function(clam_widowx_register_tests)
    get_property(dir GLOBAL PROPERTY CLAM_WIDOWX_TEST_DIR)
    get_property(cases GLOBAL PROPERTY CLAM_WIDOWX_CASES)
    set(tests widowx_preview)
    add_test(NAME widowx_preview COMMAND test_widowx_preview)
    if(TARGET clam_widowx_mujoco)
      add_test(NAME widowx_mujoco_arm COMMAND test_widowx_mujoco)
      # A demo policy with a tiny budget (seconds); the controller cases drive the robot with it.
      add_test(NAME widowx_demo_policy
               COMMAND clam_widowx_demo_policy --out ${dir}/demo --unlabeled-episodes 12 --labeled-episodes 6
                       --expert-episodes 8 --eval-episodes 4 --lam-steps 300 --policy-steps 200 --hidden 64 --quiet)
      set_tests_properties(widowx_demo_policy PROPERTIES FIXTURES_SETUP widowx_policy)
      list(APPEND tests widowx_mujoco_arm widowx_demo_policy)
    endif()
    # One ctest entry per scenario, so they run in parallel under ctest -j.
    foreach(tc ${cases})
      add_test(NAME widowx_controller_${tc} COMMAND test_widowx_controller --test-case=${tc}*)
      list(APPEND tests widowx_controller_${tc})
      if(TARGET clam_widowx_mujoco)
        set_tests_properties(widowx_controller_${tc} PROPERTIES FIXTURES_REQUIRED widowx_policy)
      endif()
    endforeach()
    set_tests_properties(${tests} PROPERTIES LABELS widowx TIMEOUT 60)
  endfunction()
  cmake_language(DEFER DIRECTORY ${PROJECT_SOURCE_DIR} CALL clam_widowx_register_tests)
endif()
