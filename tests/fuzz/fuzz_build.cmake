# The fuzz build (-DSTA_FUZZ=ON with clang-14; scripts/fuzz.sh): only the parsers' libraries
# and their own dependencies (Eigen, yaml-cpp, nlohmann-json, fmt, Cyclone DDS for the console's
# client), none of OpenCV, Ceres, Aravis or the algorithms, every file instrumented for
# libFuzzer coverage with AddressSanitizer and UndefinedBehaviorSanitizer.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "STA_FUZZ needs clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++-14 -DCMAKE_C_COMPILER=clang-14")
endif()
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt REQUIRED)
find_package(Threads REQUIRED)
find_package(CycloneDDS REQUIRED)
set(STA_ICD_DIR "${CMAKE_SOURCE_DIR}/config/icd")

add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
                    -Wno-unknown-warning-option)  # sta_warnings has GCC-only -Wno-restrict
add_link_options(-fsanitize=address,undefined)
enable_testing()

add_subdirectory(algorithms)   # sta_model only (algorithms/CMakeLists.txt stops there)
add_subdirectory(protocol)     # sta_icd, sta_capture, sta_dds
add_subdirectory(drivers/arm)  # sta_arm
# The server-side parsers, without the rest of sta_daemon and sta_console.
add_library(sta_fuzz_parsers STATIC
  server/daemon/config.cpp
  server/console/sequence.cpp
  server/console/client.cpp
  server/console/grading.cpp)
target_include_directories(sta_fuzz_parsers PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_fuzz_parsers PUBLIC sta_capture sta_dds sta_arm sta_icd sta_model fmt::fmt nlohmann_json::nlohmann_json
                      PRIVATE sta_warnings)
add_subdirectory(tests/fuzz)
