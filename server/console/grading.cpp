#include "server/console/grading.hpp"

#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"

#include <cmath>

namespace sta::console {

using json = nlohmann::json;

json pose_error_json(const Pose& T_est, const Pose& T_true) {
  const PoseError e = pose_error(T_est, T_true);
  const Eigen::Vector3d r = e.rotation_rad * 180.0 / M_PI;
  const Eigen::Vector3d t = e.translation_m * 1000.0;
  return {{"rotation_deg", {r.x(), r.y(), r.z()}},
          {"rotation_norm_deg", r.norm()},
          {"translation_mm", {t.x(), t.y(), t.z()}},
          {"translation_norm_mm", t.norm()}};
}

namespace {

Eigen::Vector2d offset_from_json(const json& j, const std::string& key) {
  if (!j.is_array() || j.size() != 2 || !j[0].is_number() || !j[1].is_number())
    throw CaptureError(key + ": expected [x, y] in mm");
  return {j[0].get<double>(), j[1].get<double>()};
}

}  // namespace

std::optional<json> truth_error(const json& loc) {
  if (!loc.is_object() || !loc.contains("truth") || !loc["truth"].is_object() || !loc["truth"].contains("T_cam_target"))
    return std::nullopt;
  if (!loc.contains("result") || !loc["result"].is_object() || !loc["result"].contains("T_cam_target")) return std::nullopt;
  const auto& truth = loc["truth"];
  const auto& result = loc["result"];
  json e = pose_error_json(pose_from_json(result["T_cam_target"], "result.T_cam_target"),
                           pose_from_json(truth["T_cam_target"], "truth.T_cam_target"));
  if (truth.contains("glove_offset_mm") && result.contains("glove_offset_mm")) {
    const Eigen::Vector2d d = offset_from_json(result["glove_offset_mm"], "result.glove_offset_mm") -
                              offset_from_json(truth["glove_offset_mm"], "truth.glove_offset_mm");
    e["glove_error_mm"] = {d.x(), d.y()};
  }
  if (loc.contains("tube_rest") && loc["tube_rest"].is_object() && loc["tube_rest"].contains("point_target_m")) {
    const auto& p = loc["tube_rest"]["point_target_m"];
    if (!p.is_array() || p.size() != 3 || !p[0].is_number() || !p[1].is_number() || !p[2].is_number())
      throw CaptureError("tube_rest.point_target_m: expected [x, y, z] in m");
    const Eigen::Vector3d rest(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
    const Eigen::Vector3d d = pose_from_json(result["T_cam_target"], "result.T_cam_target") * rest -
                              pose_from_json(truth["T_cam_target"], "truth.T_cam_target") * rest;
    e["tube_rest_error_mm"] = d.norm() * 1000.0;
  }
  return e;
}

}  // namespace sta::console
