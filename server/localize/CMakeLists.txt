# Localize a capture (the daemon's and the offline tools' shared code) and the tools
# sta-localize, sta-eval and sta bench-localize.
add_library(sta_localize localize_capture.cpp)
target_include_directories(sta_localize PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_localize PUBLIC sta_capture sta_preprocess sta_bit_carousel sta_os_container sta_tag_board opencv_imgcodecs opencv_imgproc
  PRIVATE fmt::fmt sta_warnings)

add_library(sta_localize_tools localize_tool.cpp eval_tool.cpp contrast_tool.cpp bench_localize_tool.cpp)
target_link_libraries(sta_localize_tools PUBLIC sta_localize sta_icd CLI11::CLI11 fmt::fmt Threads::Threads opencv_aruco
  PRIVATE nlohmann_json::nlohmann_json sta_warnings)
