# Bit Carousel localization (issue 5). Pure: images and ICD models in, estimates out.
add_library(sta_bit_carousel
  bolt_detector.cpp
  ring_stages.cpp
  pose_stages.cpp
  glove.cpp
  localizer.cpp)
target_include_directories(sta_bit_carousel PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_bit_carousel PUBLIC sta_estimation sta_model opencv_core opencv_imgproc PRIVATE sta_warnings)
