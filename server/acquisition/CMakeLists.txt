# The live exposure loop: auto-exposure, shadow check and bracket on a sta::Camera.
add_library(sta_acquisition exposure_sequencer.cpp)
target_include_directories(sta_acquisition PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_acquisition PUBLIC sta_preprocess sta_camera PRIVATE sta_warnings)
