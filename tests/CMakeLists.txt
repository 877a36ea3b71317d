find_package(doctest REQUIRED)
find_package(Threads REQUIRED)

# clam_add_test(NAME src...): one doctest executable registered with ctest.
function(clam_add_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE clam::clam clam_dev_flags clam_doctest_main Threads::Threads)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  add_test(NAME ${name} COMMAND ${name})
endfunction()

# Each area keeps its own list; an area's folder holds a CMakeLists.txt calling clam_add_test.
foreach(area core nn optim io data quant models train control cli robot mujoco install fuzz compile_fail)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt)
    add_subdirectory(${area})
  endif()
endforeach()
