sta_add_test_binary(sta_test_camera
  SOURCES test_pattern_source_test.cpp sim_camera_test.cpp
  LIBS sta_camera sta_icd)
