# Simulated hardware and scenes: renderer, sensor model, arm simulator, simulated GigE camera.
foreach(sub render arm gige capture)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()
