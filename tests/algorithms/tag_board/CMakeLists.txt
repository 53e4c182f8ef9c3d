sta_add_test_binary(sta_test_tag_board
  SOURCES tag_board_test.cpp
  LIBS sta_tag_board sta_icd PkgConfig::APRILTAG opencv_imgproc)
