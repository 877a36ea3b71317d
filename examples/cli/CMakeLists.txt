# Command-line tools for people who bring their own robot data (docs/method.md, "Train on your own data").
find_package(Threads REQUIRED)
foreach(tool clam_train clam_annotate clam_make_synthetic)
  add_executable(${tool} ${tool}.cpp)
  target_link_libraries(${tool} PRIVATE clam::clam clam_examples_common clam_dev_flags Threads::Threads)
  string(REPLACE "_" "-" exe ${tool})
  set_target_properties(${tool} PROPERTIES OUTPUT_NAME ${exe})
endforeach()
# clam-ckpt: checkpoints <-> safetensors (docs/weights.md); CLI11 and nlohmann-json.
find_package(CLI11 REQUIRED)
add_executable(clam_ckpt clam_ckpt.cpp)
target_link_libraries(clam_ckpt PRIVATE clam::safetensors clam_dev_flags CLI11::CLI11)
set_target_properties(clam_ckpt PROPERTIES OUTPUT_NAME clam-ckpt)
