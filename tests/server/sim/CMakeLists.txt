# The simulators' command lines (server/sim): sta-sim in process, and `sta arm-sim` and
# `sta sim-gige` as processes (they run ${STA_BINARY_DIR}/server/sta, hence the dependency).
# The simulated camera's frames are tested in tests/simulators/gige.
sta_add_test_binary(sta_test_simulator_tools
  SOURCES sim_cli_test.cpp arm_sim_process_test.cpp sim_gige_cli_test.cpp
  LIBS sta_simulator_tools sta_arm_sim sta_arm sta_capture sta_icd nlohmann_json::nlohmann_json
  TIMEOUT 300)
add_dependencies(sta_test_simulator_tools sta)
