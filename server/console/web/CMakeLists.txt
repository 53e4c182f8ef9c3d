# `sta console-web`: the browser console (docs/consoles.md, "The web console"). HTTP is
# cpp-httplib from Debian (libcpp-httplib-dev: a compiled library plus its header).
find_package(PkgConfig REQUIRED)
pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

# The page is plain HTML/CSS/JS in page.html, embedded at build time: the bench has no network,
# so nothing is fetched from elsewhere (page_header.cmake writes page.hpp).
set(page_header ${CMAKE_CURRENT_BINARY_DIR}/generated/server/console/web/page.hpp)
add_custom_command(OUTPUT ${page_header}
  COMMAND ${CMAKE_COMMAND} -DIN=${CMAKE_CURRENT_SOURCE_DIR}/page.html -DOUT=${page_header} -P ${CMAKE_CURRENT_SOURCE_DIR}/page_header.cmake
  DEPENDS page.html page_header.cmake
  COMMENT "Embedding the web console's page")

add_library(sta_console_web feed.cpp web_console.cpp web_tool.cpp ${page_header})
target_include_directories(sta_console_web PUBLIC ${CMAKE_SOURCE_DIR} PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_compile_definitions(sta_console_web PRIVATE STA_DEFAULT_DDS_CONFIG="${CMAKE_SOURCE_DIR}/config/dds/loopback.xml")
target_link_libraries(sta_console_web PUBLIC sta_console PkgConfig::CPP_HTTPLIB PRIVATE sta_warnings)
