# Template slots give readable errors: each source here uses a wrong custom optimizer, loss,
# quantizer or run-time policy and must NOT compile; its test builds it and passes only when the
# build fails with the named static_assert message (check_compile_fail.cmake). The objects are
# not part of `all`. The tests share the build tree, so they run one at a time.
function(clam_compile_fail name expect)
  add_library(compile_fail_${name} OBJECT EXCLUDE_FROM_ALL ${name}.cpp)
  target_link_libraries(compile_fail_${name} PRIVATE clam::clam)
  add_test(NAME compile_fail_${name}
           COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${CMAKE_BINARY_DIR} -DTARGET=compile_fail_${name} "-DEXPECT=${expect}"
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/check_compile_fail.cmake)
  set_tests_properties(compile_fail_${name} PROPERTIES RESOURCE_LOCK clam_build_tree LABELS compile_fail TIMEOUT 300)
endfunction()

clam_compile_fail(optimizer_without_step "must define step(ParameterSet<T>&, double lr_factor)")
clam_compile_fail(optimizer_without_state "must be copyable and define save(Checkpoint&, prefix) const")
clam_compile_fail(loss_not_a_template "must define static T forward_backward<T>(pred, target, Mat<T>* grad, T scale)")
clam_compile_fail(quantizer_without_aux_loss "must define aux_loss(cache) const")
clam_compile_fail(runtime_policy_decoder_dropped "is declared without an action decoder (DecoderNet = void)")
