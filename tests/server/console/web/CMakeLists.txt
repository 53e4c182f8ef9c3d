# `sta console-web` against a real `sta egsed` (both as processes; runs ${STA_BINARY_DIR}/server/sta),
# spoken to with httplib::Client.
sta_add_test_binary(server_console_web_test
  SOURCES web_console_test.cpp
  LIBS sta_console_web sta_capture nlohmann_json::nlohmann_json
  TIMEOUT 180 LABELS console dds e2e)
add_dependencies(server_console_web_test sta)
