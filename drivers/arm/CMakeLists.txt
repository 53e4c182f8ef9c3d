# The arm controller client: CAN protocol, transports (SocketCAN, SOCK_SEQPACKET), CanArm.
add_library(sta_arm
  arm.cpp
  arm_config.cpp
  can_protocol.cpp
  can_transport.cpp
  can_arm.cpp)
target_include_directories(sta_arm PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_arm PUBLIC sta_model sta_icd Threads::Threads PRIVATE fmt::fmt sta_warnings)
