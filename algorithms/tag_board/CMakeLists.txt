# OS lid and workbench localization from AprilTag markers (issue 14). Pure: images and ICD
# models in, estimates out; libapriltag's detector lives only inside detect_tags' call.
add_library(sta_tag_board
  detect.cpp
  corner_refine.cpp
  pattern_search.cpp
  localizer.cpp)
target_include_directories(sta_tag_board PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_tag_board PUBLIC sta_estimation sta_model opencv_core opencv_imgproc opencv_calib3d
  PRIVATE PkgConfig::APRILTAG sta_warnings)
