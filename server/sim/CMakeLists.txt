# The simulators' command lines: sta-sim (captures, datasets, flat fields), sta arm-sim and
# sta sim-gige (the simulated arm controller and GigE camera as processes). Thin files over the
# libraries of simulators/.
add_library(sta_simulator_tools sim_tool.cpp arm_sim_tool.cpp sim_gige_tool.cpp)
target_include_directories(sta_simulator_tools PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_simulator_tools
  PUBLIC sta_sim_capture sta_render sta_capture sta_icd sta_arm_sim sta_arm sta_sim_gige
  PRIVATE CLI11::CLI11 fmt::fmt opencv_imgcodecs sta_warnings)
