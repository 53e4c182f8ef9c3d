# sta-sim and sta bench-render (linked into the one executable through sta_tools).
add_library(sta_sim_tools
  sim_config.cpp
  capture_writer.cpp
  sim_tool.cpp
  bench_render_tool.cpp)
target_include_directories(sta_sim_tools PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_sim_tools
  PUBLIC sta_render sta_capture sta_icd
  PRIVATE CLI11::CLI11 fmt::fmt opencv_imgcodecs sta_warnings)
