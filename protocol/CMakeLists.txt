# On-disk and on-wire interfaces: the ICD files, the capture format, the DDS dictionary.
add_library(sta_icd
  icd/yaml_reader.cpp
  icd/icd_loader.cpp)
target_include_directories(sta_icd PUBLIC ${CMAKE_SOURCE_DIR})
target_compile_definitions(sta_icd PRIVATE STA_DEFAULT_ICD_DIR="${STA_ICD_DIR}")
target_link_libraries(sta_icd PUBLIC sta_model yaml-cpp PRIVATE sta_warnings)

foreach(sub capture dds)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()
