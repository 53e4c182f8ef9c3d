// The sta-capture/1 and sta-result/1 formats (../shared/icd/capture-format.md).
// Reading validates every rule of the format and throws CaptureError naming the key or
// file at fault; writing is atomic (temporary name, fsync, rename).
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <nlohmann/json.hpp>

#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace sta {

class CaptureError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CaptureFrame {
  std::string file;
  double exposure_us = 0.0;
};

struct CaptureView {
  std::optional<Pose> T_base_flange;
  std::vector<CaptureFrame> frames;
  std::optional<Pose> truth_T_cam_target;  // views[].T_cam_target in truth
};

struct CaptureManifest {
  std::string target;
  std::optional<std::string> camera_file;   // relative to the capture folder
  std::optional<CameraModel> camera_inline;
  std::optional<std::string> flat_field_file;
  std::vector<CaptureView> views;
  std::optional<Pose> prior_T_cam_target;
  std::optional<Pose> prior_T_base_target;
  std::optional<int> slot;
  std::optional<std::vector<int>> occupied_slots;
  nlohmann::json truth;  // kept verbatim; localizers never look at it
  nlohmann::json extra;  // unknown top-level keys, preserved on rewrite
};

// Parses and validates capture.json text. `source` names the file in errors.
CaptureManifest parse_capture_manifest(const std::string& json_text, const std::string& source);
nlohmann::json capture_manifest_to_json(const CaptureManifest& m);

// Reads <dir>/capture.json, checks that every frame file exists, resolves the camera model.
struct Capture {
  std::filesystem::path dir;
  CaptureManifest manifest;
  CameraModel camera;
};
Capture read_capture(const std::filesystem::path& dir);

struct LocalizationResult {
  std::string target;
  std::string status = "failed";  // ok | failed | alarm
  std::string error;
  std::optional<Pose> T_cam_target;
  std::optional<Eigen::Matrix<double, 6, 6>> covariance_6x6;
  std::optional<Eigen::Vector2d> glove_offset_mm;
  std::optional<Pose> T_base_target;
  std::optional<Eigen::Vector3d> grasp_point_base_m;
  std::optional<Eigen::Vector3d> axis_base;
  nlohmann::json views;        // rga per-view figures
  nlohmann::json diagnostics = nlohmann::json::object();
};

nlohmann::json result_to_json(const LocalizationResult& r);
LocalizationResult parse_result(const nlohmann::json& j, const std::string& source);

// The camera model in the keys and layout of the ICD's camera file (read back by
// parse_camera_model, exactly: nlohmann writes doubles with round-trip precision). YAML reads
// JSON, so the same text serves a capture's inline `camera` and a written camera file. The
// calibration_uncertainty block is written when the model states one.
nlohmann::json camera_model_to_json(const CameraModel& c);

nlohmann::json pose_to_json(const Pose& T);
// Parses a row-major 4x4 list; throws CaptureError naming `key` when it is not a rigid transform.
Pose pose_from_json(const nlohmann::json& j, const std::string& key);

// Writes `text` to `path` atomically: a temporary file in the same folder, fsync, rename,
// fsync of the folder. A crash leaves either the old file or the new one.
void write_file_atomic(const std::filesystem::path& path, const std::string& text);

}  // namespace sta
