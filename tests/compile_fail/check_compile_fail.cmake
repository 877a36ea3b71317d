# cmake -DBUILD_DIR=... -DTARGET=... -DEXPECT=... -P check_compile_fail.cmake
# Builds TARGET and succeeds only if the build FAILS and its output contains EXPECT.
execute_process(COMMAND ${CMAKE_COMMAND} --build ${BUILD_DIR} --target ${TARGET} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc EQUAL 0)
  message(FATAL_ERROR "${TARGET} compiled, but it must not:\n${out}")
endif()
string(FIND "${out}" "${EXPECT}" at)
if(at EQUAL -1)
  message(FATAL_ERROR "${TARGET} failed to compile, but without the message '${EXPECT}':\n${out}")
endif()
message(STATUS "${TARGET}: refused with '${EXPECT}'")
