# End-to-end runs of the command-line tools and of the stand-alone custom-variant example.
if(TARGET clam_train)
  add_test(NAME cli_train_annotate
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/train_annotate.sh $<TARGET_FILE:clam_make_synthetic>
                   $<TARGET_FILE:clam_train> $<TARGET_FILE:clam_annotate> ${CMAKE_CURRENT_BINARY_DIR}/cli_run)
endif()
add_test(NAME example_custom_variant
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/custom_variant.sh ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/custom_variant)
# clam-ckpt: checkpoints <-> safetensors, and safetensors written and read by plain Python.
find_program(CLAM_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
find_program(CLAM_PYTHON3 NAMES python3)
if(TARGET clam_ckpt AND TARGET clam_train AND CLAM_PYTHON3)
  add_test(NAME cli_ckpt
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/ckpt_tool.sh $<TARGET_FILE:clam_make_synthetic> $<TARGET_FILE:clam_train>
                   $<TARGET_FILE:clam_ckpt> ${CLAM_PYTHON3} ${CMAKE_CURRENT_BINARY_DIR}/cli_ckpt)
endif()
# scripts/torch_to_clam.py: numpy only (clam-layout state_dicts, errors), and with PyTorch (paper-sized
# random models; clam's act() against PyTorch). Skipped (77) where the interpreter lacks them.
if(TARGET clam_ckpt AND CLAM_PYTHON3)
  add_test(NAME converter_plain
           COMMAND ${CLAM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/converter_plain.py $<TARGET_FILE:clam_ckpt>
                   ${CMAKE_CURRENT_BINARY_DIR}/converter_plain)
  add_test(NAME converter_torch
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/torch_convert.sh ${CLAM_PYTHON3} $<TARGET_FILE:clam_ckpt>
                   $<TARGET_FILE:test_torch_policy> ${CMAKE_CURRENT_BINARY_DIR}/converter_torch)
  set_tests_properties(converter_plain converter_torch PROPERTIES SKIP_RETURN_CODE 77)
endif()
# clam-import: h5py-written D4RL and robomimic files -> .npy (exactly the original data) -> clam-train.
if(TARGET clam_import AND TARGET clam_train AND CLAM_PYTHON3)
  add_test(NAME cli_hdf5_import_train
           COMMAND ${CLAM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/hdf5_import_train.py $<TARGET_FILE:clam_make_synthetic>
                   $<TARGET_FILE:clam_train> $<TARGET_FILE:clam_import> ${CMAKE_CURRENT_BINARY_DIR}/hdf5_import_train
                   --lam-steps 300 --policy-steps 200 --hidden 32 --latent-dim 4 --batch 32)
  set_tests_properties(cli_hdf5_import_train PROPERTIES SKIP_RETURN_CODE 77)
endif()
if(TARGET clam_train)
  add_test(NAME cli_run_output
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_output.sh $<TARGET_FILE:clam_make_synthetic>
                   $<TARGET_FILE:clam_train> $<TARGET_FILE:clam_annotate> ${CMAKE_CURRENT_BINARY_DIR}/cli_run_output)
endif()
# clam-train on uint8 image observations with the ACT policy.
if(TARGET clam_train AND TARGET clam_annotate AND CLAM_PYTHON3)
  add_test(NAME cli_train_images
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/train_images.sh ${CLAM_PYTHON3} $<TARGET_FILE:clam_train> ${CMAKE_CURRENT_BINARY_DIR}/cli_train_images
                   $<TARGET_FILE:clam_annotate>)
endif()
