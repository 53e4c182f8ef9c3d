#include "server/daemon/pipelines.hpp"

#include "protocol/icd/yaml_reader.hpp"
#include "server/acquisition/exposure_sequencer.hpp"
#include "server/localize/localize_capture.hpp"

#include <fmt/core.h>

#include <chrono>
#include <set>

namespace sta::daemon {

void attach_pipelines(Hardware& hw, const DaemonConfig& config, const Icd& icd) {
  const CameraModel model = hw.camera_model;
  hw.bracket = [model](Camera& camera, const AcquisitionRequest& req) {
    acquisition::AcquisitionOptions opt;
    opt.exposure.step = req.config->bracket_ratio;
    opt.exposure.max_bracket_frames = req.config->bracket_frames;
    opt.start_exposure_us = req.config->exposure_us;
    opt.grab_timeout = std::chrono::milliseconds(static_cast<int64_t>(req.config->frame_timeout_s * 1000));
    acquisition::ExposureSequencer seq(camera, model, opt);
    const auto result = seq.acquire([&](const acquisition::AcquisitionProgress& p) {
      if (req.abort->load()) throw Aborted("aborted during acquisition");
      req.progress(p.phase == preprocess::ExposurePhase::highlight ? "exposure" : "bracket",
                   std::min(0.95, 0.1 * p.frame_number),
                   fmt::format("frame {} at {:.1f} us{}", p.frame_number, p.planned_us, p.message.empty() ? "" : ": " + p.message));
    });
    std::vector<FrameToArchive> frames;
    for (const auto& f : result.bracket) frames.push_back({f.frame.image, f.applied_us});
    return frames;
  };
  const auto options = localize_options_from_icd(icd);
  auto icd_copy = std::make_shared<const Icd>(icd);
  // The preprocessors' per-camera tables (flat-field map, sensor model) are built once per
  // camera configuration, here for the configured one, not per command: one for each tonemap
  // depth the taught targets take (the tag boards' 8 bits, the others' float).
  auto cache = std::make_shared<PreprocessorCache>();
  {
    const cv::Mat flat = hw.flat_field ? *hw.flat_field : cv::Mat();
    std::set<int> depths = {CV_32F};
    for (const auto& [target, pose] : config.taught_T_base_target) depths.insert(tonemap_depth_for(target));
    try {
      for (const int depth : depths) (void)cache->lease(hw.camera_model, flat, depth);
    } catch (const preprocess::PreprocessError& e) {
      throw ConfigError(config.file.string(), "camera.flat_field", e.what());
    }
  }
  for (const auto& [target, pose] : config.taught_T_base_target) {
    hw.localizers[target] = [icd_copy, options, cache](const Capture& capture, const CaptureImages& images,
                                                       LocalizationTiming& timing, cv::Mat& overlay) {
      LocalizeDetail detail;
      PreprocessedCapture pre;
      auto result = localize_images(capture, images, *icd_copy, options, cache.get(), &detail, &pre);
      timing.preprocessing_ms = pre.load_ms + pre.preprocess_ms;
      timing.tables_ms = pre.tables_ms;
      timing.localization_ms = detail.localize_ms;
      const auto t0 = std::chrono::steady_clock::now();
      overlay = localization_overlay(pre, capture, *icd_copy, detail);
      timing.overlay_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      return result;
    };
  }
}

}  // namespace sta::daemon
