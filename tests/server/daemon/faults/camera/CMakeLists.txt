# Camera faults against the real daemon: `sta arm-sim` + `sta sim-gige` + `sta egsed` (camera
# backend aravis:127.0.0.2) as processes, with a lossy GigE Vision relay (gige_relay.*) on
# 127.0.0.2 between the camera and the server. sim-gige binds 127.0.0.1:3956 like the other
# GigE tests, hence the shared lock (and a private network namespace when run beside another
# worktree). Runs ${STA_BINARY_DIR}/server/sta.
sta_add_test_binary(server_daemon_faults_camera_test
  SOURCES camera_faults_test.cpp gige_relay.cpp
  LIBS sta_sim_gige sta_capture nlohmann_json::nlohmann_json
  TIMEOUT 240 LABELS dds e2e aravis faults
  RESOURCE_LOCK gige_fake_camera)
add_dependencies(server_daemon_faults_camera_test sta)
