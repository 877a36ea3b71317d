# Tests of the MuJoCo experiment library (examples/mujoco). Built only when that library is.
if(NOT TARGET clam_mujoco)
  return()
endif()

set(CLAM_MUJOCO_TESTS png env widowx policies datagen render)
foreach(t ${CLAM_MUJOCO_TESTS})
  clam_add_test(test_mujoco_${t} ${t}_tests.cpp)
  target_link_libraries(test_mujoco_${t} PRIVATE clam_mujoco)
endforeach()
