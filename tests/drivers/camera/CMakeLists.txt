# The in-memory V4L2 device, for the camera tests and the supervisor's.
add_library(sta_test_fake_v4l2 STATIC fake_v4l2_device.cpp)
target_include_directories(sta_test_fake_v4l2 PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_test_fake_v4l2 PUBLIC sta_camera PRIVATE sta_warnings)

# Every case shares the fake GigE camera's port, so the whole binary takes the lock.
sta_add_test_binary(sta_test_camera
  SOURCES test_pattern_source_test.cpp sim_camera_test.cpp frame_id_unwrapper_test.cpp aravis_camera_test.cpp
          frame_info_stamp_test.cpp
          v4l2_format_test.cpp v4l2_device_test.cpp v4l2_camera_test.cpp camera_base_test.cpp
          timed_camera_test.cpp camera_factory_test.cpp
  LIBS sta_camera sta_test_fake_v4l2 sta_icd PkgConfig::ARAVIS
  RESOURCE_LOCK gige_fake_camera)
