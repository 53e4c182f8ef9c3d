# sta-bench: benchmark tools that print figures (not tests). `sta-bench preprocess` lives
# here; `sta-bench NAME` dispatches to the registered tool "bench-NAME".
add_library(sta_bench_tools bench_tool.cpp preprocess_bench.cpp)
target_include_directories(sta_bench_tools PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_bench_tools
  PUBLIC sta_preprocess
  PRIVATE sta_icd CLI11::CLI11 opencv_photo opencv_imgproc opencv_calib3d nlohmann_json::nlohmann_json sta_warnings)
