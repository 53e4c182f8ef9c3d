add_library(sta_capture capture_format.cpp)
target_link_libraries(sta_capture PUBLIC sta_icd nlohmann_json::nlohmann_json PRIVATE sta_warnings)
