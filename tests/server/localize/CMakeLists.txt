# Runs the sta binary (sta-sim for a capture, sta-localize on it): build `sta` first.
sta_add_test_binary(sta_test_localize_tool
  SOURCES localize_tool_test.cpp
  LIBS sta_capture sta_icd opencv_imgcodecs
  TIMEOUT 600)
