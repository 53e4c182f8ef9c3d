sta_add_test_binary(sta_test_arm_driver
  SOURCES can_protocol_test.cpp can_transport_test.cpp workspace_test.cpp can_arm_test.cpp
  LIBS sta_arm sta_arm_sim sta_icd
  TIMEOUT 60)
