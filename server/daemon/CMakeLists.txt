# sta-egsed: the EGSE server library (config, archive, command execution, DDS front end).
add_library(sta_daemon
  config.cpp
  archive.cpp
  archive_verify.cpp
  archive_tool.cpp
  png_writer.cpp
  event_log.cpp
  command_records.cpp
  peers.cpp
  daemon.cpp
  backends.cpp
  pipelines.cpp
  tag_board_tasks.cpp
  egsed_tool.cpp
  bench_daemon_tool.cpp)
target_include_directories(sta_daemon PUBLIC ${CMAKE_SOURCE_DIR})
# The archive's PNG encoder (png_writer.cpp): Debian libdeflate-dev (CRC-32, Adler-32) and
# zlib1g-dev (adler32_combine, joining the strips' checksums).
find_package(PkgConfig REQUIRED)
find_package(ZLIB REQUIRED)
pkg_check_modules(STA_LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
target_link_libraries(sta_daemon
  PUBLIC sta_dds sta_capture sta_icd sta_model sta_camera sta_arm sta_arm_sim sta_render sta_preprocess sta_acquisition sta_localize
         sta_os_container
         opencv_core opencv_imgproc opencv_imgcodecs spdlog::spdlog fmt::fmt CLI11::CLI11 nlohmann_json::nlohmann_json
  PRIVATE sta_console sta_warnings PkgConfig::STA_LIBDEFLATE ZLIB::ZLIB)
target_compile_definitions(sta_daemon PRIVATE
  STA_DEFAULT_SERVER_CONFIG="${CMAKE_SOURCE_DIR}/config/server/sim.yaml"
  STA_DEFAULT_DDS_CONFIG="${CMAKE_SOURCE_DIR}/config/dds/loopback.xml")
