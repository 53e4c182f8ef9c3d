# Every case shares the fake GigE camera's port, so the whole binary takes the lock.
sta_add_test_binary(sta_test_camera
  SOURCES test_pattern_source_test.cpp sim_camera_test.cpp frame_id_unwrapper_test.cpp aravis_camera_test.cpp
          v4l2_format_test.cpp v4l2_device_test.cpp camera_factory_test.cpp
  LIBS sta_camera sta_icd PkgConfig::ARAVIS
  RESOURCE_LOCK gige_fake_camera)
