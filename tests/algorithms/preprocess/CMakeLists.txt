sta_add_test_binary(sta_test_preprocess
  SOURCES hdr_merge_test.cpp flat_field_test.cpp tonemap_test.cpp undistort_test.cpp exposure_control_test.cpp rim_contrast_test.cpp
  LIBS sta_preprocess sta_icd opencv_imgproc)
