# The command line `sta arm-sim` is tested in tests/server/sim.
sta_add_test_binary(sta_test_arm_sim
  SOURCES motion_model_test.cpp arm_sim_test.cpp
  LIBS sta_arm_sim sta_arm sta_icd
  TIMEOUT 60)
