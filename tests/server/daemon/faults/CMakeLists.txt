# Fault tests against the real server process (issue 15): each fault injected, the typed
# error, the recovery and a figure printed by the test. Run them in a private network
# namespace (COMMON: unshare -n); the storage test mounts a tmpfs (root) or skips.
sta_add_test_binary(server_daemon_faults_test
  SOURCES arm_faults_test.cpp server_faults_test.cpp storage_faults_test.cpp
  LIBS sta_daemon sta_capture nlohmann_json::nlohmann_json
  TIMEOUT 240 LABELS dds e2e faults)
add_dependencies(server_daemon_faults_test sta)
