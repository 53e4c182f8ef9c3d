// OS container localization (issue 13): slot detection (slot_detector.hpp), the two-ring
// model fit that survives a prior off by 15 cm / 15 deg, Kuhn-Munkres assignment, circle PnP
// on every matched slot (all are fixed to the target), covariance with the calibration's
// share and the Cramer-Rao bound, and the shared status rules.
// Pure: a preprocessed image, the ICD models and the prior in; estimates out.
#pragma once

#include "algorithms/common/circle_pnp.hpp"
#include "algorithms/common/pose_status.hpp"
#include "algorithms/common/stage_trace.hpp"
#include "algorithms/model/icd_types.hpp"
#include "algorithms/os_container/held_tube.hpp"
#include "algorithms/os_container/slot_detector.hpp"

#include <opencv2/core.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace sta::os_container {

struct LocalizerOptions {
  PriorBound prior_bound;
  DetectorOptions detector;
  CirclePnpOptions pnp;
  std::uint64_t seed = 13;  // any randomised search is deterministic for a given input and seed
  int min_slots_ok = 6;     // fewer matched slots than this: alarm (< 4: failed)
  // Added in quadrature to each centre's noise sigma (what the edge fit's own covariance
  // cannot see: PSF shape, boss-height and chamfer assumptions, calibration sub-pixel error).
  double feature_sigma_floor_px = 0.02;
};

// What the caller knows besides the image (manifest keys `slot`, `occupied_slots`).
struct ViewContext {
  std::optional<int> served_slot;            // the slot the arm aims at (empty: a tube is coming)
  std::optional<std::vector<int>> occupied;  // which slots hold tubes, when known
  std::optional<HeldTube> held_tube;         // the tube in front of the camera, when one is held
};

// The pose fields (PoseEstimate) from every matched slot, then diagnostics.
struct Localization : PoseEstimate {
  // Diagnostics and overlay material.
  std::vector<SlotDetection> detections;
  std::vector<std::pair<int, int>> matches;  // (slot index, detection index)
  std::vector<int> unexplained_slots;        // expected in view, unoccluded, with no detection
  int hypotheses = 0;                        // model instances scored
  double runner_up_cost_ratio = 0.0;         // best other instance's cost over the chosen one's
  DetectorStats detector;
  ExpectedSlotSize expected;
  StageTrace trace;
  double detect_ms = 0, match_ms = 0, pose_ms = 0;  // phase times from the trace
};

// The whole chain on one preprocessed image.
Localization localize(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid,
                      const CameraModel& cam, const OsContainerModel& model, const Pose& prior_T_cam_target,
                      const ViewContext& view, const LocalizerOptions& opt);

}  // namespace sta::os_container
