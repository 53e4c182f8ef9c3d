# The DDS dictionary: sta.idl compiled by Cyclone's C generator at build time, plus the
# C++ layer. The generated .c is compiled as C (g++ rejects its dds_alignof) and without
# the project's warnings (generated code).
set(STA_IDL ${CMAKE_CURRENT_SOURCE_DIR}/sta.idl)
find_program(STA_IDLC idlc REQUIRED)
set(STA_IDL_OUT ${CMAKE_CURRENT_BINARY_DIR}/generated/protocol/dds)
add_custom_command(
  OUTPUT ${STA_IDL_OUT}/sta.c ${STA_IDL_OUT}/sta.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${STA_IDL_OUT}
  COMMAND ${STA_IDLC} -l c -o ${STA_IDL_OUT} ${STA_IDL}
  DEPENDS ${STA_IDL}
  COMMENT "idlc -l c sta.idl"
  VERBATIM)
add_library(sta_dds_idl STATIC ${STA_IDL_OUT}/sta.c)
set_source_files_properties(${STA_IDL_OUT}/sta.c PROPERTIES LANGUAGE C)
target_include_directories(sta_dds_idl PUBLIC ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(sta_dds_idl PUBLIC CycloneDDS::ddsc)

add_library(sta_dds dds.cpp messages.cpp command_dictionary.cpp roles.cpp)
target_include_directories(sta_dds PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_dds PUBLIC sta_dds_idl CycloneDDS::ddsc nlohmann_json::nlohmann_json PRIVATE fmt::fmt sta_warnings)
