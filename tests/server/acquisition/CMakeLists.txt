sta_add_test_binary(sta_test_acquisition
  SOURCES exposure_sequencer_test.cpp
  LIBS sta_acquisition sta_camera sta_preprocess sta_icd opencv_imgproc)
