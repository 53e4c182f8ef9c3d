# Scene and sensor simulator: analytic ray tracer for the ICD targets, ICD sensor model,
# and the FrameSource that the simulated cameras use.
add_library(sta_render
  scene.cpp
  renderer.cpp
  sensor.cpp
  effects.cpp
  scene_frame_source.cpp)
target_include_directories(sta_render PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_render
  PUBLIC sta_model opencv_core Threads::Threads
  PRIVATE opencv_imgproc PkgConfig::APRILTAG sta_warnings)
