# Pure algorithms: images and models in, estimates out. No I/O, no globals.
add_library(sta_model
  model/icd_types.cpp
  geometry/camera_projection.cpp
  geometry/pose.cpp
  geometry/viewpoint.cpp)
target_include_directories(sta_model PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_model PUBLIC Eigen3::Eigen PRIVATE sta_warnings)
if(STA_FUZZ)
  return()  # the fuzz build needs the model types only (tests/fuzz/fuzz_build.cmake)
endif()

foreach(sub common preprocess bit_carousel os_container tag_board)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()
