find_package(benchmark REQUIRED)
find_package(OpenMP COMPONENTS CXX)
# One executable per bench/*.cpp, plus variants of it:
#  - NAME_omp   (OpenMP found, CLAM_BENCH_OPENMP on): built with -fopenmp, so Eigen threads its matrix products
#                (Eigen::setNbThreads) and clam's optimizer loops run in parallel;
#  - NAME_blas  (CLAM_WITH_BLAS=ON): linked to clam::clam_blas, products in OpenBLAS (and, with
#                OpenMP, clam's own sweeps threaded as in NAME_omp).
# OpenMP and BLAS reach these benchmark targets only, never clam::clam. Optimisation flags come
# from CMAKE_BUILD_TYPE=Release (-O3 -DNDEBUG) and CLAM_NATIVE=ON (-march=native); scripts/bench
# sets both.
file(GLOB CLAM_BENCH_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
foreach(src ${CLAM_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE clam::clam clam_dev_flags benchmark::benchmark ${CMAKE_DL_LIBS})
  if(OpenMP_CXX_FOUND AND CLAM_BENCH_OPENMP)
    add_executable(${name}_omp ${src})
    target_link_libraries(${name}_omp PRIVATE clam::clam clam_dev_flags benchmark::benchmark OpenMP::OpenMP_CXX ${CMAKE_DL_LIBS})
  endif()
  if(TARGET clam_blas)
    add_executable(${name}_blas ${src})
    target_link_libraries(${name}_blas PRIVATE clam::clam_blas clam_dev_flags benchmark::benchmark ${CMAKE_DL_LIBS})
    # OpenMP too, for the library's own sweeps (optimizer, clipping, zeroing: core/parallel.hpp);
    # the products stay in OpenBLAS's threads, never called from inside a parallel region.
    if(OpenMP_CXX_FOUND)
      target_link_libraries(${name}_blas PRIVATE OpenMP::OpenMP_CXX)
    endif()
  endif()
endforeach()
# bench_phases*: the per-phase breakdown of a training step; it alone compiles the CLAM_PHASE
# scopes of the library in (core/phase_timer.hpp).
foreach(t bench_phases bench_phases_omp bench_phases_blas)
  if(TARGET ${t})
    target_compile_definitions(${t} PRIVATE CLAM_PHASE_TIMING)
  endif()
endforeach()
