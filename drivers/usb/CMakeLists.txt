# USB hot-plug for USB3 Vision and UVC cameras, and the supervisor that turns device
# arrivals and losses into camera reconnects.
add_library(sta_usb
  usb_device_class.cpp
  usb_watcher.cpp
  camera_supervisor.cpp)
target_include_directories(sta_usb PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_usb PUBLIC sta_camera Threads::Threads PRIVATE PkgConfig::LIBUSB sta_warnings)
