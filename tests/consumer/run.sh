#!/usr/bin/env bash
# Builds and runs the consumer project (tests/consumer/main.cpp) against clam, the two ways a user
# can take clam:
#   run.sh <clam source dir> <work dir> [install]  cmake --install clam into <work dir>/prefix, then a
#                                                  project doing find_package(clam CONFIG REQUIRED)
#   run.sh <clam source dir> <work dir> subdir     tests/consumer_subdir: add_subdirectory(<clam source>)
# Both use clam::clam (main.cpp) and clam::robot (robot_main.cpp) and nothing else, and both check in
# the consumer's compile commands that clam passes on C++20 but no warning, optimisation or sanitizer
# flags.
set -euo pipefail

[ $# -ge 2 ] || { echo "usage: $0 <clam source dir> <work dir> [install|subdir]" >&2; exit 2; }
src=$(cd "$1" && pwd)
work=$2
mode=${3:-install}
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
jobs=${CLAM_CONSUMER_JOBS:-2}

# The consumer must see only what clam gives it: no flags from the caller's environment, and a
# build type without flags of its own.
unset CXXFLAGS CPPFLAGS LDFLAGS CMAKE_BUILD_TYPE CMAKE_PREFIX_PATH || true
rm -rf "$work"
mkdir -p "$work"

# Fails if the consumer's compile command for SOURCE (default main.cpp) carries flags that came from clam.
check_flags() {
  local db=$1 source=${2:-main.cpp}
  [ -f "$db" ] || { echo "FAIL: $db not written" >&2; exit 1; }
  local cmd
  cmd=$(grep -E '"command"' "$db" | grep "consumer/$source" || true)
  [ -n "$cmd" ] || { echo "FAIL: no compile command for $source in $db" >&2; exit 1; }
  echo "consumer compile command: $cmd"
  if grep -Eq -- '-std=(gnu|c)\+\+(20|2a|23|2b)' <<<"$cmd"; then :; else
    echo "FAIL: clam::clam did not pass on C++20" >&2; exit 1
  fi
  local leaked
  leaked=$(grep -Eo -- '(^| )-(W[^ ]*|O[0-9sgz]?|march=[^ ]*|mtune=[^ ]*|fsanitize[^ ]*|fno-omit-frame-pointer|g[0-9]?|ffast-math|D_GLIBCXX_DEBUG|DNDEBUG)( |$)' <<<"$cmd" || true)
  if [ -n "$leaked" ]; then
    echo "FAIL: flags leaked into the consumer: $leaked" >&2
    exit 1
  fi
  echo "ok: no warning / optimisation / sanitizer flags in the consumer's compile command"
}

case "$mode" in
  install)
    echo "== configure clam (tests, examples, benchmarks off) and install it into $work/prefix"
    cmake -S "$src" -B "$work/clam-build" -DCMAKE_BUILD_TYPE=Release \
      -DCLAM_BUILD_TESTS=OFF -DCLAM_BUILD_EXAMPLES=OFF -DCLAM_BUILD_BENCHMARKS=OFF >"$work/clam-configure.log" ||
      { cat "$work/clam-configure.log"; exit 1; }
    cmake --install "$work/clam-build" --prefix "$work/prefix" >"$work/install.log" || { cat "$work/install.log"; exit 1; }
    for f in include/clam/clam.hpp include/clam/core/layer.hpp include/clam/nn/gradient_check.hpp \
             include/clam/robot/arm/widowx.hpp include/clam/robot/testing/sim_servo_bus.hpp \
             lib/cmake/clam/clamConfig.cmake lib/cmake/clam/clamConfigVersion.cmake lib/cmake/clam/clamTargets.cmake; do
      [ -f "$work/prefix/$f" ] || { echo "FAIL: $f was not installed" >&2; exit 1; }
    done
    echo "installed $(grep -c . "$work/install.log") files"
    # The version file is architecture-independent (header-only) and SameMinorVersion: evaluate it
    # as a 32-bit project asking for 0.1 (suitable) and for 0.2 (not compatible) would.
    cat >"$work/version-check.cmake" <<'CMAKE'
cmake_minimum_required(VERSION 3.20)  # policies as in a real project (CMP0012: if(TRUE))
foreach(want 0.1 0.2)
  string(REPLACE "." ";" parts "${want}")
  list(GET parts 0 PACKAGE_FIND_VERSION_MAJOR)
  list(GET parts 1 PACKAGE_FIND_VERSION_MINOR)
  set(PACKAGE_FIND_VERSION "${want}")
  set(PACKAGE_FIND_VERSION_COUNT 2)
  set(CMAKE_SIZEOF_VOID_P 4)
  unset(PACKAGE_VERSION_COMPATIBLE)
  unset(PACKAGE_VERSION_UNSUITABLE)
  include("${VERSION_FILE}")
  message(STATUS "find_package(clam ${want}) from a 32-bit project: compatible=${PACKAGE_VERSION_COMPATIBLE} unsuitable=${PACKAGE_VERSION_UNSUITABLE}")
  if(want STREQUAL "0.1" AND (NOT PACKAGE_VERSION_COMPATIBLE OR PACKAGE_VERSION_UNSUITABLE))
    message(FATAL_ERROR "clam 0.1 should satisfy 0.1 on any architecture")
  endif()
  if(want STREQUAL "0.2" AND PACKAGE_VERSION_COMPATIBLE)
    message(FATAL_ERROR "SameMinorVersion: 0.1 must not satisfy 0.2")
  endif()
endforeach()
CMAKE
    cmake -DVERSION_FILE="$work/prefix/lib/cmake/clam/clamConfigVersion.cmake" -P "$work/version-check.cmake"
    # Move the install away from the build tree's absolute paths: a relocatable package still works.
    mv "$work/prefix" "$work/relocated-prefix"
    prefix="$work/relocated-prefix"

    echo "== configure the consumer with find_package(clam CONFIG) against $prefix"
    cmake -S "$here" -B "$work/consumer-build" -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_BUILD_TYPE= \
      -DCMAKE_EXPORT_COMPILE_COMMANDS=ON -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF
    clam_dir=$(grep '^clam_DIR:' "$work/consumer-build/CMakeCache.txt" | cut -d= -f2-)
    case "$clam_dir" in
      "$prefix"/*) echo "ok: clam found in the installed copy ($clam_dir)" ;;
      *) echo "FAIL: clam was found at '$clam_dir', not in the installed prefix $prefix" >&2; exit 1 ;;
    esac
    if grep -q -- "$src/include" "$work/consumer-build/compile_commands.json"; then
      echo "FAIL: the consumer compiles against the source tree, not the installed headers" >&2; exit 1
    fi
    cmake --build "$work/consumer-build" -j"$jobs"
    check_flags "$work/consumer-build/compile_commands.json"
    check_flags "$work/consumer-build/compile_commands.json" robot_main.cpp
    echo "== run the consumer"
    (cd "$work/consumer-build" && ./clam_consumer)
    echo "== run the clam::robot consumer"
    (cd "$work/consumer-build" && ./clam_consumer_robot)
    ;;
  subdir)
    echo "== configure tests/consumer_subdir with add_subdirectory($src)"
    cmake -S "$here/../consumer_subdir" -B "$work/subdir-build" -DCLAM_SOURCE_DIR="$src" -DCMAKE_BUILD_TYPE= \
      -DCMAKE_EXPORT_COMPILE_COMMANDS=ON
    cmake --build "$work/subdir-build" --target clam_consumer_subdir clam_consumer_subdir_robot -j"$jobs"
    check_flags "$work/subdir-build/compile_commands.json"
    check_flags "$work/subdir-build/compile_commands.json" robot_main.cpp
    echo "== run the consumer"
    (cd "$work/subdir-build" && ./clam_consumer_subdir)
    echo "== run the clam::robot consumer"
    (cd "$work/subdir-build" && ./clam_consumer_subdir_robot)
    ;;
  *)
    echo "unknown mode '$mode' (install or subdir)" >&2
    exit 2
    ;;
esac
echo "== consumer ($mode): passed"
