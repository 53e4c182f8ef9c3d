# The capture writer and the simulation config (simulators/capture): OS scene options and
# their truth; tag-board clutter, tilt and per-tag truth. The other targets' capture tests sit with the renderer's (tests/simulators/render).
sta_add_test_binary(sta_sim_capture_test
  SOURCES os_capture_test.cpp tag_capture_test.cpp
  LIBS sta_render sta_sim_capture sta_os_container sta_capture opencv_imgcodecs
  TIMEOUT 300)
