# MuJoCo side of the CLAM experiment: environments, experts, data generation, evaluation, rendering.
# Debian 12: libmujoco-dev 2.2.2 (needs libqhull-dev and libgl-dev for its CMake config to load).
find_package(mujoco REQUIRED)
find_package(Threads REQUIRED)
find_package(OpenGL COMPONENTS EGL)

add_library(clam_mujoco STATIC
  src/mj_env.cpp
  src/locomotion.cpp
  src/locomotion_models.cpp
  src/widowx.cpp
  src/widowx_model.cpp
  src/ik.cpp
  src/policies.cpp
  src/manipulation_experts.cpp
  src/ars.cpp
  src/tasks.cpp
  src/datagen.cpp
  src/evaluate.cpp
  src/frames.cpp
  src/render.cpp)
add_library(clam::mujoco ALIAS clam_mujoco)
target_include_directories(clam_mujoco PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_features(clam_mujoco PUBLIC cxx_std_20)
target_link_libraries(clam_mujoco PUBLIC clam::clam mujoco::mujoco Threads::Threads PRIVATE clam_dev_flags)
target_link_libraries(clam_mujoco INTERFACE clam_examples_common)  # for clam_mujoco/png.hpp (libpng); its own sources need none

# Rendering is optional at build time: without EGL, Renderer throws a clear error at run time.
if(OpenGL_EGL_FOUND AND TARGET OpenGL::EGL AND TARGET OpenGL::OpenGL)
  target_link_libraries(clam_mujoco PRIVATE OpenGL::EGL OpenGL::OpenGL)
  target_compile_definitions(clam_mujoco PRIVATE CLAM_MUJOCO_HAVE_EGL=1)
  message(STATUS "clam_mujoco: headless EGL rendering enabled")
else()
  message(STATUS "clam_mujoco: EGL not found, rendering disabled (Renderer throws at run time)")
endif()

add_executable(clam-mujoco-data tools/data_main.cpp)
target_link_libraries(clam-mujoco-data PRIVATE clam_mujoco clam_dev_flags)
add_executable(clam-mujoco-render tools/render_main.cpp)
target_link_libraries(clam-mujoco-render PRIVATE clam_mujoco clam_dev_flags)
