# End-to-end runs of the command-line tools and of the stand-alone custom-variant example.
if(TARGET clam_train)
  add_test(NAME cli_train_annotate
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/train_annotate.sh $<TARGET_FILE:clam_make_synthetic>
                   $<TARGET_FILE:clam_train> $<TARGET_FILE:clam_annotate> ${CMAKE_CURRENT_BINARY_DIR}/cli_run)
endif()
add_test(NAME example_custom_variant
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/custom_variant.sh ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/custom_variant)
if(TARGET clam_train)
  add_test(NAME cli_run_output
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_output.sh $<TARGET_FILE:clam_make_synthetic>
                   $<TARGET_FILE:clam_train> $<TARGET_FILE:clam_annotate> ${CMAKE_CURRENT_BINARY_DIR}/cli_run_output)
endif()
