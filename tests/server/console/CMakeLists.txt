# sta-console's acceptance sequences: loading (sequences/*.yaml and bad files), judging
# outcomes, the JUnit/HTML reports, run_sequence against an in-process stand-in server over
# DDS on the loopback configuration, and `sta console run` as a process (runs
# ${STA_BINARY_DIR}/server/sta).
sta_add_test_binary(server_console_test
  SOURCES sequence_load_test.cpp sequence_check_test.cpp sequence_report_test.cpp sequence_run_test.cpp console_cli_test.cpp
  LIBS sta_console nlohmann_json::nlohmann_json
  TIMEOUT 120 LABELS console dds)
add_dependencies(server_console_test sta)
