# End to end through the bench camera driver: `sta arm-sim`, `sta sim-gige` and `sta egsed`
# (camera backend aravis:127.0.0.1, arm backend sim:<socket>) as separate processes, commands
# over DDS on the loopback configuration. sim-gige binds 127.0.0.1:3956 like the fake camera
# of the camera and sim-gige tests, hence the shared lock. Runs ${STA_BINARY_DIR}/server/sta.
sta_add_test_binary(server_daemon_aravis_test
  SOURCES egsed_aravis_e2e_test.cpp
  LIBS sta_sim_gige sta_capture sta_model opencv_imgcodecs nlohmann_json::nlohmann_json
  TIMEOUT 300 LABELS dds e2e aravis
  RESOURCE_LOCK gige_fake_camera)
add_dependencies(server_daemon_aravis_test sta)
