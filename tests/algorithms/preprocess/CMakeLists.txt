sta_add_test_binary(sta_test_preprocess
  SOURCES hdr_merge_test.cpp flat_field_test.cpp
  LIBS sta_preprocess sta_icd opencv_imgproc)
