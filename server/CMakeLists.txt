# The daemon, the console and the offline tools: one executable `sta`, one main.
add_library(sta_tools
  tool_registry.cpp
  icd_tool.cpp)
target_include_directories(sta_tools PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_tools PUBLIC sta_icd sta_capture CLI11::CLI11 fmt::fmt PRIVATE sta_os_container sta_warnings)
add_subdirectory(localize)
target_link_libraries(sta_tools PRIVATE sta_localize_tools)
add_subdirectory(hwcheck)
target_link_libraries(sta_tools PRIVATE sta_hwcheck)
add_subdirectory(sim)
target_link_libraries(sta_tools PRIVATE sta_simulator_tools)
add_subdirectory(daemon)
add_subdirectory(acquisition)
add_subdirectory(bench)
target_link_libraries(sta_tools PRIVATE sta_bench_tools)
target_link_libraries(sta_tools PRIVATE sta_daemon)
add_subdirectory(console)
target_link_libraries(sta_tools PRIVATE sta_console)
add_subdirectory(console/web)
target_link_libraries(sta_tools PRIVATE sta_console_web)

add_executable(sta main.cpp)
target_link_libraries(sta PRIVATE sta_tools sta_warnings)

# Tool names as symlinks next to the binary (sta-localize, sta-sim, ...).
set(STA_TOOL_NAMES icd localize eval contrast bench-localize hwcheck arm-sim bench-can sim bench-render bench bench-camera egsed console console-web sim-gige bench-daemon archive CACHE INTERNAL "")
foreach(tool ${STA_TOOL_NAMES})
  add_custom_command(TARGET sta POST_BUILD
    COMMAND ${CMAKE_COMMAND} -E create_symlink sta ${CMAKE_CURRENT_BINARY_DIR}/sta-${tool})
endforeach()
install(TARGETS sta RUNTIME DESTINATION bin)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/config/icd DESTINATION share/sta)
