# sta-console's acceptance sequences: loading (sequences/*.yaml and bad files), judging
# outcomes, the JUnit/HTML reports, and run_sequence against an in-process stand-in server
# over DDS on the loopback configuration.
sta_add_test_binary(server_console_test
  SOURCES sequence_load_test.cpp sequence_check_test.cpp sequence_report_test.cpp sequence_run_test.cpp
  LIBS sta_console nlohmann_json::nlohmann_json
  TIMEOUT 120 LABELS console dds)
