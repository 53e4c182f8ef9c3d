// Loads the ICD folder into the typed structures of algorithms/model/icd_types.hpp.
// Every malformed or incomplete file is rejected with a ConfigError naming the file
// (relative to the ICD folder) and the key path.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "protocol/icd/yaml_reader.hpp"

#include <filesystem>
#include <string>

namespace sta {

CameraModel parse_camera_model(const YamlNode& root);
HandEye parse_hand_eye(const YamlNode& root);
ViewpointSet parse_viewpoints(const YamlNode& root);
BitCarouselModel parse_bit_carousel(const YamlNode& root);
OsContainerModel parse_os_container(const YamlNode& root);
RgaModel parse_rga(const YamlNode& root);
TagBoardModel parse_tag_board(const YamlNode& root);

CameraModel load_camera_model(const std::filesystem::path& file, const std::string& display_name = "");

// Loads all files of an ICD folder (camera/, arm/, targets/).
Icd load_icd(const std::filesystem::path& icd_dir);

// The project's shipped ICD copy (config/icd), or STA_ICD_DIR from the environment.
std::filesystem::path default_icd_dir();

}  // namespace sta
