# Hardware behind small interfaces: cameras, the arm controller, USB hot-plug.
foreach(sub camera arm usb)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()
