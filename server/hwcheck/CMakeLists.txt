add_library(sta_hwcheck hwcheck_tool.cpp)
target_include_directories(sta_hwcheck PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_hwcheck PUBLIC sta_camera sta_arm sta_arm_sim sta_icd PRIVATE CLI11::CLI11 fmt::fmt sta_warnings)
