# End to end: `sta arm-sim` and `sta sim-gige` as separate processes, the camera opened by
# AravisCamera at 127.0.0.1 as on the bench. sim-gige binds 127.0.0.1:3956 like the fake
# camera of the camera tests, hence the shared lock. Runs ${STA_BINARY_DIR}/server/sta.
sta_add_test_binary(sta_test_sim_gige
  SOURCES sim_gige_test.cpp
  LIBS sta_sim_gige sta_acquisition sta_camera sta_arm sta_icd PkgConfig::ARAVIS
  TIMEOUT 180
  RESOURCE_LOCK gige_fake_camera)
