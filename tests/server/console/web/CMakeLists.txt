# `sta console-web` against a real `sta egsed` (both as processes; runs ${STA_BINARY_DIR}/server/sta),
# spoken to with httplib::Client.
sta_add_test_binary(server_console_web_test
  SOURCES web_console_test.cpp
  LIBS sta_console_web sta_capture nlohmann_json::nlohmann_json
  TIMEOUT 180 LABELS console dds e2e)
add_dependencies(server_console_web_test sta)
# The wall-clock step for the test of a command's age (wall_clock_step.cpp: LD_PRELOAD).
add_library(sta_test_wall_clock_step MODULE wall_clock_step.cpp)
target_link_libraries(sta_test_wall_clock_step PRIVATE ${CMAKE_DL_LIBS})
target_compile_definitions(server_console_web_test PRIVATE STA_WALL_CLOCK_STEP_SO="$<TARGET_FILE:sta_test_wall_clock_step>")
add_dependencies(server_console_web_test sta_test_wall_clock_step)
