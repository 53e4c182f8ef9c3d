# Interoperability with another vendor's DDS: a console on eProsima Fast DDS (Debian
# libfastrtps-dev) whose types fastddsgen generates from protocol/dds/sta.idl at build time,
# against a real sta-egsed on simulated hardware. Without -typeobject: Cyclone 0.10 drops
# endpoint announcements that carry XTypes type information (docs/consoles.md).
# When Fast DDS or fastddsgen (a Java program) is missing, CTest reports one skipped test
# saying what to install, instead of a suite that silently lacks the check.
find_program(STA_FASTDDSGEN fastddsgen)
find_package(fastcdr QUIET)
find_package(fastrtps QUIET)
set(sta_fastdds_missing "")
if(NOT STA_FASTDDSGEN)
  set(sta_fastdds_missing "fastddsgen not found (apt-get install fastddsgen default-jre-headless)")
elseif(NOT fastrtps_FOUND OR NOT fastcdr_FOUND)
  set(sta_fastdds_missing "Fast DDS not found (apt-get install libfastrtps-dev)")
else()
  execute_process(COMMAND ${STA_FASTDDSGEN} -version RESULT_VARIABLE sta_fastddsgen_rc OUTPUT_QUIET ERROR_QUIET)
  if(NOT sta_fastddsgen_rc EQUAL 0)
    set(sta_fastdds_missing "fastddsgen does not run (no Java? apt-get install default-jre-headless)")
  endif()
endif()
if(sta_fastdds_missing)
  message(WARNING "Fast DDS interop test will be reported as skipped: ${sta_fastdds_missing}")
  add_test(NAME FastDdsConsole.Skipped COMMAND ${CMAKE_COMMAND} -E echo "SKIPPED: ${sta_fastdds_missing}")
  set_tests_properties(FastDdsConsole.Skipped PROPERTIES SKIP_REGULAR_EXPRESSION "SKIPPED:" LABELS "dds;interop")
  return()
endif()

# The generated code follows the IDL: a new topic or enum in sta.idl is generated here too.
set(sta_fastdds_out ${CMAKE_CURRENT_BINARY_DIR}/generated)
set(sta_fastdds_generated ${sta_fastdds_out}/sta.cxx ${sta_fastdds_out}/sta.h
    ${sta_fastdds_out}/staPubSubTypes.cxx ${sta_fastdds_out}/staPubSubTypes.h)
add_custom_command(
  OUTPUT ${sta_fastdds_generated}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${sta_fastdds_out}
  COMMAND ${STA_FASTDDSGEN} -replace -d ${sta_fastdds_out} ${CMAKE_SOURCE_DIR}/protocol/dds/sta.idl
  DEPENDS ${CMAKE_SOURCE_DIR}/protocol/dds/sta.idl
  COMMENT "fastddsgen sta.idl (Fast DDS types for the interop console)"
  VERBATIM)
# Generated code: without the project's warnings.
add_library(sta_fastdds_types STATIC ${sta_fastdds_out}/sta.cxx ${sta_fastdds_out}/staPubSubTypes.cxx)
target_include_directories(sta_fastdds_types PUBLIC ${sta_fastdds_out})
target_link_libraries(sta_fastdds_types PUBLIC fastrtps fastcdr)

add_library(sta_fastdds_console STATIC fastdds_console.cpp)
target_include_directories(sta_fastdds_console PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_fastdds_console PUBLIC sta_fastdds_types PRIVATE sta_warnings)

sta_add_test_binary(protocol_dds_fastdds_test
  SOURCES fastdds_interop_test.cpp
  LIBS sta_fastdds_console yaml-cpp nlohmann_json::nlohmann_json
  TIMEOUT 240 LABELS dds interop e2e)
add_dependencies(protocol_dds_fastdds_test sta)
