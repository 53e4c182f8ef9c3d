// Grading localizations against the simulator's truth: the grader's job (the console's
// sequence checker, the tests), never the daemon's, which only passes the simulator's true
// pose through (`truth`, marked as such). One error definition, the ICD's, as sta-eval
// computes it (algorithms/geometry pose_error): rotation error = rotation vector of
// R_est * R_true^T, translation error = t_est - t_true, both in the camera frame.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <nlohmann/json.hpp>

#include <optional>

namespace sta::console {

// {rotation_deg [3], rotation_norm_deg, translation_mm [3], translation_norm_mm}.
nlohmann::json pose_error_json(const Pose& T_est, const Pose& T_true);

// One localization as the daemon reports it ({viewpoint, result: sta-result/1, truth:
// {T_cam_target, glove_offset_mm}}) graded against its truth: pose_error_json of
// result.T_cam_target against truth.T_cam_target, plus glove_error_mm [2] (estimate - truth)
// when both glove offsets are there, plus tube_rest_error_mm (|estimate - truth| of the
// workbench's tube rest point, result.T_cam_target and truth.T_cam_target applied to the
// reported tube_rest.point_target_m) when the localization reports one. nullopt without a
// truth pose or without an estimate.
// Throws CaptureError naming the key of a pose or offset that is malformed.
std::optional<nlohmann::json> truth_error(const nlohmann::json& localization);

}  // namespace sta::console
