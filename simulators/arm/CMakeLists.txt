# The arm simulator (controller side of the CAN protocol). Its command line, `sta arm-sim`,
# and the CAN benchmark live in server/ (server/sim, server/bench).
add_library(sta_arm_sim
  motion_model.cpp
  arm_sim.cpp)
target_include_directories(sta_arm_sim PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(sta_arm_sim PUBLIC sta_arm sta_model sta_icd Threads::Threads PRIVATE sta_warnings)
