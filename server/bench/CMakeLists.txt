# sta-bench: benchmark tools that print figures (not tests). `sta-bench preprocess` lives
# here; `sta-bench NAME` dispatches to the registered tool "bench-NAME". The renderer's, the
# CAN link's and the camera's benchmarks (bench-render, bench-can, bench-camera) are here too,
# over the libraries they measure.
add_library(sta_bench_tools bench_tool.cpp preprocess_bench.cpp
  bench_render_tool.cpp bench_can_tool.cpp bench_camera_tool.cpp)
target_include_directories(sta_bench_tools PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_bench_tools
  PUBLIC sta_preprocess
  PRIVATE sta_icd sta_render sta_arm_sim sta_arm sta_camera PkgConfig::ARAVIS CLI11::CLI11 fmt::fmt opencv_photo opencv_imgproc opencv_calib3d nlohmann_json::nlohmann_json sta_warnings)
