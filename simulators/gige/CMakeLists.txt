# The simulated GigE Vision camera: Aravis's fake GigE device serving renders of the simulated
# world from the simulated arm's pose. Its command line, `sta sim-gige`, is server/sim.
add_library(sta_sim_gige
  gige_world.cpp
  sim_gige_camera.cpp)
target_include_directories(sta_sim_gige PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_sim_gige
  PUBLIC sta_render sta_icd sta_model Threads::Threads
  PRIVATE sta_sim_capture PkgConfig::ARAVIS sta_warnings)

# The GenICam description sim-gige serves, compiled into the library so that the device does
# not depend on where an XML file is installed. Editing the XML re-runs this step.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/sim_gige_camera.xml)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/sim_gige_camera.xml STA_SIM_GIGE_XML)
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/generated/sim_gige_genicam.cpp
  CONTENT "// Generated from simulators/gige/sim_gige_camera.xml: do not edit.\n#include \"simulators/gige/sim_gige_camera.hpp\"\n\nconst char* sta::gige::sim_gige_genicam_xml() {\n  return R\"GENICAM(@STA_SIM_GIGE_XML@)GENICAM\";\n}\n"
  @ONLY)
target_sources(sta_sim_gige PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated/sim_gige_genicam.cpp)
