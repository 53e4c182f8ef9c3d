# arm_sim_process_test runs ${STA_BINARY_DIR}/server/sta arm-sim, which the full build
# (scripts/test.sh) makes; no target dependency, so that the unit tests build without the
# whole `sta` executable.
sta_add_test_binary(sta_test_arm_sim
  SOURCES motion_model_test.cpp arm_sim_test.cpp arm_sim_process_test.cpp
  LIBS sta_arm_sim sta_arm sta_icd
  TIMEOUT 60)
