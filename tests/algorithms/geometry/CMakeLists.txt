sta_add_test_binary(sta_test_geometry
  SOURCES camera_projection_test.cpp pose_test.cpp viewpoint_test.cpp
  LIBS sta_model sta_icd)
