# Fuzz targets of the parsers that read outside input (issue 15; docs/reliability.md, "Fuzzing").
# The targets (one function each, targets.hpp) build in both configurations:
# - the normal build links them into a replay test that runs every committed corpus input;
# - the fuzz build (-DSTA_FUZZ=ON, clang-14, scripts/fuzz.sh) links each into a libFuzzer
#   binary with ASan + UBSan (+ LeakSanitizer) and registers a bounded run of each with CTest.
set(STA_FUZZ_TARGETS capture_manifest daemon_config command_params sequence can_frames)
add_library(sta_fuzz_targets STATIC
  rejection.cpp
  scratch_file.cpp
  capture_manifest_target.cpp
  command_params_target.cpp
  yaml_file_targets.cpp
  can_frames_target.cpp)
target_include_directories(sta_fuzz_targets PUBLIC ${CMAKE_SOURCE_DIR})
target_compile_definitions(sta_fuzz_targets PRIVATE STA_FUZZ_ICD_DIR="${STA_ICD_DIR}")

if(STA_FUZZ)
  target_link_libraries(sta_fuzz_targets PUBLIC sta_fuzz_parsers PRIVATE sta_warnings)
  set(STA_FUZZ_SECONDS 20 CACHE STRING "seconds each fuzz target runs under CTest")
  foreach(t ${STA_FUZZ_TARGETS})
    add_executable(fuzz_${t} libfuzzer_main.cpp)
    target_compile_definitions(fuzz_${t} PRIVATE STA_FUZZ_TARGET=${t})
    target_link_libraries(fuzz_${t} PRIVATE sta_fuzz_targets sta_warnings)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    # New inputs go to the build folder's work corpus; the committed one is read only.
    set(work ${CMAKE_BINARY_DIR}/fuzz-corpus/${t})
    file(MAKE_DIRECTORY ${work} ${CMAKE_BINARY_DIR}/fuzz-tmp/${t})
    add_test(NAME Fuzz.${t}
      COMMAND fuzz_${t} -max_total_time=${STA_FUZZ_SECONDS} -timeout=10 -rss_limit_mb=2048 -print_final_stats=1
              -artifact_prefix=${CMAKE_BINARY_DIR}/fuzz-artifacts-${t}- ${work} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
    set_tests_properties(Fuzz.${t} PROPERTIES TIMEOUT 600
      ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1;TMPDIR=${CMAKE_BINARY_DIR}/fuzz-tmp/${t}")
  endforeach()
else()
  target_link_libraries(sta_fuzz_targets PUBLIC sta_capture sta_daemon sta_console sta_dds sta_arm PRIVATE sta_warnings)
  sta_add_test_binary(sta_test_fuzz_replay SOURCES replay_test.cpp LIBS sta_fuzz_targets)
endif()
