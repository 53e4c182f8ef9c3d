// Grading a localization the daemon returned, against the simulator's world in the test
// itself (never the daemon's own word): the truth is where the world puts the target, seen
// from the camera at the flange pose the stage reports. Exact when the arm's telemetry is
// noise-free (the pose reported is the pose the camera rendered from, up to CAN quantisation).
#pragma once

#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"

#include <nlohmann/json.hpp>

#include <cmath>

namespace sta::test {

struct StageTruth {
  Pose T_cam_target;                 // truth, at the reported flange pose
  double translation_mm = NAN, rotation_deg = NAN;  // |estimate - truth|
};

// `stage`: one element of an approach result's "stages" (T_base_flange, result.T_cam_target).
inline StageTruth grade_stage(const nlohmann::json& stage, const Pose& T_flange_cam, const Pose& T_base_target) {
  StageTruth g;
  const Pose T_base_flange = pose_from_json(stage.at("T_base_flange"), "T_base_flange");
  g.T_cam_target = (T_base_flange * T_flange_cam).inverse() * T_base_target;
  const PoseError e = pose_error(pose_from_json(stage.at("result").at("T_cam_target"), "result.T_cam_target"), g.T_cam_target);
  g.translation_mm = e.translation_m.norm() * 1000.0;
  g.rotation_deg = rad2deg(e.rotation_rad.norm());
  return g;
}

}  // namespace sta::test
