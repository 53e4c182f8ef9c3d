# The simulated GigE Vision camera: Aravis's fake GigE device serving renders of the simulated
# world from the simulated arm's pose. Its command line, `sta sim-gige`, is server/sim.
add_library(sta_sim_gige
  gige_world.cpp
  sim_gige_camera.cpp)
target_include_directories(sta_sim_gige PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_sim_gige
  PUBLIC sta_render sta_icd sta_model Threads::Threads
  PRIVATE sta_sim_tools PkgConfig::ARAVIS sta_warnings)
