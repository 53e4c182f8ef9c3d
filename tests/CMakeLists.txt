# Tests mirror the source tree: tests/<area>/<module>/ holds the tests of <area>/<module>/,
# one GoogleTest binary per folder, every test case registered with CTest.
include(GoogleTest)

# sta_add_test_binary(NAME SOURCES a.cpp b.cpp LIBS lib1 lib2 [TIMEOUT s] [LABELS l]
#                     [RESOURCE_LOCK name])
# RESOURCE_LOCK keeps every test case of the binary from running at the same time as any
# other case holding the same lock (e.g. "gige_fake_camera": one fake GigE camera on
# 127.0.0.1:3956 at a time), even under ctest -j.
function(sta_add_test_binary name)
  cmake_parse_arguments(T "" "TIMEOUT;RESOURCE_LOCK" "SOURCES;LIBS;LABELS" ${ARGN})
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 120)
  endif()
  add_executable(${name} ${T_SOURCES})
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gmock GTest::gtest_main sta_warnings)
  target_compile_definitions(${name} PRIVATE
    STA_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    STA_BINARY_DIR="${CMAKE_BINARY_DIR}"
    STA_TEST_ICD_DIR="${STA_ICD_DIR}"
    STA_SHARED_ICD_DIR="${STA_SHARED_ICD_DIR}")
  set(properties TIMEOUT ${T_TIMEOUT})
  # Labels go on the folder (one binary per folder): gtest_discover_tests flattens a list-valued
  # property, so LABELS "a;b" would give every case the label a only.
  if(T_LABELS)
    set_property(DIRECTORY APPEND PROPERTY LABELS ${T_LABELS})
  endif()
  if(T_RESOURCE_LOCK)
    list(APPEND properties RESOURCE_LOCK "${T_RESOURCE_LOCK}")
  endif()
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST PROPERTIES ${properties})
endfunction()

file(GLOB_RECURSE test_dirs LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(d ${test_dirs})
  if(IS_DIRECTORY ${d} AND EXISTS ${d}/CMakeLists.txt)
    add_subdirectory(${d})
  endif()
endforeach()
