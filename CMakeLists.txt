cmake_minimum_required(VERSION 3.25)
project(sta_vision_egse VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

option(STA_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(STA_WERROR "Treat warnings as errors" ON)
option(STA_FUZZ "Build only the libFuzzer targets of tests/fuzz (clang-14, ASan + UBSan): scripts/fuzz.sh" OFF)

find_program(CCACHE ccache)
if(CCACHE)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE})
endif()

# Warnings apply to the project's own targets only (see sta_warnings), not to
# generated IDL code or third-party headers.
add_library(sta_warnings INTERFACE)
target_compile_options(sta_warnings INTERFACE
  $<$<COMPILE_LANGUAGE:CXX>:-Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast
    -Wcast-align -Woverloaded-virtual -Wformat=2 -Wimplicit-fallthrough
    -Wno-restrict>  # GCC 12 reports false -Wrestrict in std::string at -O3 (GCC PR 105329)
  $<$<AND:$<COMPILE_LANGUAGE:CXX>,$<BOOL:${STA_WERROR}>>:-Werror>)
if(STA_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
# -O3 for the per-pixel loops of the renderer and the preprocessing.
string(REPLACE "-O2" "-O3" CMAKE_CXX_FLAGS_RELWITHDEBINFO "${CMAKE_CXX_FLAGS_RELWITHDEBINFO}")
string(REPLACE "-O2" "-O3" CMAKE_CXX_FLAGS_RELEASE "${CMAKE_CXX_FLAGS_RELEASE}")
# Line tables (-g1) by default: backtraces, sanitizer reports and profilers keep functions, files
# and lines, and a compile takes 30-40 % less CPU than with full -g (measured on daemon.cpp and
# circle_pnp.cpp: 31.6 -> 22.7 s, 38.8 -> 23.0 s). For variables in a debugger: -DSTA_FULL_DEBUG_INFO=ON.
option(STA_FULL_DEBUG_INFO "Full debug information (-g) in RelWithDebInfo instead of line tables (-g1)" OFF)
if(NOT STA_FULL_DEBUG_INFO)
  foreach(lang C CXX)
    string(REGEX REPLACE "(^| )-g( |$)" "\\1-g1\\2" CMAKE_${lang}_FLAGS_RELWITHDEBINFO "${CMAKE_${lang}_FLAGS_RELWITHDEBINFO}")
  endforeach()
endif()
# lld when it is installed (install-deps.sh installs it): it links one 280 MB test binary in
# 1.6 s of CPU against GNU ld's 7.5 s, and the suite has about thirty of them.
# Unity builds: each target compiles its sources in batches of up to 16 files, one translation
# unit a batch, so the heavy headers (Eigen decompositions, Ceres, OpenCV, GoogleTest) are parsed
# and instantiated once a batch, not once a file: the 12 estimation test files took 53.1 CPU-s
# apart and 23.3 as one batch. A clean build (CI) is what this is for; for a tight edit-compile
# loop on a few files, configure with -DSTA_UNITY_BUILD=OFF. Files with their own compile options
# are left out of the batches by CMake.
option(STA_UNITY_BUILD "Compile each target's sources as unity batches" ON)
set(CMAKE_UNITY_BUILD ${STA_UNITY_BUILD})
set(CMAKE_UNITY_BUILD_BATCH_SIZE 16)
find_program(STA_LLD ld.lld)
if(STA_LLD)
  add_link_options(-fuse-ld=lld)
endif()

if(STA_FUZZ)
  include(tests/fuzz/fuzz_build.cmake)
  return()
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs calib3d photo ximgproc dnn)
find_package(Ceres REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(Threads REQUIRED)
find_package(CycloneDDS REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET aravis-0.8)
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)
pkg_check_modules(APRILTAG REQUIRED IMPORTED_TARGET apriltag)
find_package(GTest REQUIRED)

# The shipped copy of the interface control data, and where the customer's
# original lives in a development checkout (tests compare the two).
set(STA_ICD_DIR "${CMAKE_SOURCE_DIR}/config/icd")
set(STA_SHARED_ICD_DIR "${CMAKE_SOURCE_DIR}/../shared/icd")

enable_testing()

add_subdirectory(algorithms)
add_subdirectory(protocol)
add_subdirectory(drivers)
add_subdirectory(simulators)
add_subdirectory(server)
add_subdirectory(tests)
