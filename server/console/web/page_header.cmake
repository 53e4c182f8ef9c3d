# page.html -> page.hpp: the page as one raw string literal (cmake -DIN=... -DOUT=... -P).
file(READ ${IN} page)
string(FIND "${page}" ")sta_page\"" clash)
if(NOT clash EQUAL -1)
  message(FATAL_ERROR "${IN} contains the raw-string delimiter )sta_page\"")
endif()
file(WRITE ${OUT}.tmp "// Generated from server/console/web/page.html by page_header.cmake: do not edit.\n#pragma once\n#include <string_view>\nnamespace sta::console::web {\ninline constexpr std::string_view kPageHtml = R\"sta_page(${page})sta_page\";\n}\n")
file(RENAME ${OUT}.tmp ${OUT})
