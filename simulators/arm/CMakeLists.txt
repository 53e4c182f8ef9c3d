# The arm simulator (controller side of the CAN protocol) and the arm tools.
add_library(sta_arm_sim
  motion_model.cpp
  arm_sim.cpp)
target_include_directories(sta_arm_sim PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_arm_sim PUBLIC sta_arm sta_model sta_icd Threads::Threads PRIVATE sta_warnings)

# Tools linked into `sta` (server/CMakeLists.txt): arm-sim, bench-can.
add_library(sta_arm_tools arm_sim_tool.cpp bench_can_tool.cpp)
target_include_directories(sta_arm_tools PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_arm_tools PUBLIC sta_arm_sim sta_arm PRIVATE CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json
  sta_warnings)
