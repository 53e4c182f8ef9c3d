# The web console's page in headless Chromium (skipped without one) against `sta console-web`
# and a real `sta egsed`, all as processes (runs ${STA_BINARY_DIR}/server/sta). Label browser:
# `ctest -L browser` runs it, `-LE browser` leaves it out.
sta_add_test_binary(server_console_web_page_test
  SOURCES page_test.cpp chromium.cpp
  LIBS sta_console_web sta_capture nlohmann_json::nlohmann_json
  TIMEOUT 120 LABELS browser console dds e2e)
add_dependencies(server_console_web_page_test sta)
