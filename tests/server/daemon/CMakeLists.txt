sta_add_test_binary(server_daemon_test
  SOURCES config_archive_test.cpp archive_verify_test.cpp command_records_test.cpp peers_test.cpp png_writer_test.cpp egsed_e2e_test.cpp localization_topic_test.cpp tag_board_tasks_test.cpp egsed_security_test.cpp egsed_multibench_test.cpp
  LIBS sta_daemon sta_console sta_capture sta_os_container nlohmann_json::nlohmann_json
  TIMEOUT 240 LABELS dds e2e)
# The end-to-end tests run the sta executable as separate processes.
add_dependencies(server_daemon_test sta)
# Load and soak (issue 15): many consoles against one sta-egsed, every answer counted, and the
# server's memory, file descriptors and threads over thousands of commands. Own binary: its
# cases take minutes, not seconds.
sta_add_test_binary(server_daemon_load_test
  SOURCES load_test.cpp soak_test.cpp
  LIBS sta_console sta_dds nlohmann_json::nlohmann_json
  TIMEOUT 900)
add_dependencies(server_daemon_load_test sta)
