# sta-console: commands, live watch and acceptance sequences against sta-egsed.
add_library(sta_console client.cpp grading.cpp sequence.cpp console_tool.cpp)
target_include_directories(sta_console PUBLIC ${CMAKE_SOURCE_DIR})
target_compile_definitions(sta_console PRIVATE STA_DEFAULT_DDS_CONFIG="${CMAKE_SOURCE_DIR}/config/dds/loopback.xml")
target_link_libraries(sta_console PUBLIC sta_dds sta_icd sta_capture fmt::fmt CLI11::CLI11 nlohmann_json::nlohmann_json PRIVATE sta_warnings)
