# Camera backends behind drivers/camera/camera.hpp: simulated, Aravis (GigE/USB3 Vision), V4L2.
add_library(sta_camera
  camera.cpp
  camera_base.cpp
  test_pattern_source.cpp
  sim_camera.cpp
  aravis_camera.cpp
  v4l2_format.cpp
  v4l2_device.cpp
  v4l2_camera.cpp
  aravis_fake_camera_process.cpp
  camera_factory.cpp)
target_include_directories(sta_camera PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_camera PUBLIC sta_model opencv_core Threads::Threads PRIVATE PkgConfig::ARAVIS sta_warnings)

