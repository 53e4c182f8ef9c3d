# Preprocessing: exposure control, flat-field, HDR merge, tonemapping, distortion correction.
# Pure: images and models in, images and plans out.
add_library(sta_preprocess
  sensor_model.cpp
  frame_statistics.cpp
  exposure_control.cpp
  flat_field.cpp
  hdr_merge.cpp
  tonemap.cpp
  undistort.cpp
  preprocessor.cpp
  rim_contrast.cpp)
target_include_directories(sta_preprocess PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_preprocess PUBLIC sta_model opencv_core opencv_imgproc opencv_calib3d PRIVATE sta_warnings)
# The per-pixel loops select with float compares; under the default -ftrapping-math GCC keeps
# those as branches and does not vectorise the loops. Nothing here relies on FP traps.
target_compile_options(sta_preprocess PRIVATE -fno-trapping-math -ffp-contract=off)
# GCC 12's AVX-512 intrinsics initialise their "undefined" operands from themselves and warn
# about it inside the header wherever they are inlined (GCC bug 105593).
set_source_files_properties(hdr_merge.cpp tonemap.cpp undistort.cpp PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)
