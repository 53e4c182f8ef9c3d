#include "server/localize/localize_capture.hpp"

#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>

namespace sta {

namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

cv::Mat load_raw(const std::filesystem::path& path, const CameraModel& cam, const std::string& key) {
  cv::Mat img = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (img.empty()) throw CaptureError(path.string() + ": " + key + ": cannot decode the image");
  if (img.type() != CV_16UC1)
    throw CaptureError(path.string() + ": " + key + ": expected a 16-bit grayscale PNG");
  if (img.cols != cam.width || img.rows != cam.height)
    throw CaptureError(path.string() + ": " + key + ": image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                       ", the camera model says " + std::to_string(cam.width) + "x" + std::to_string(cam.height));
  return img;
}

}  // namespace

LocalizeOptions localize_options_from_icd(const Icd& icd) {
  LocalizeOptions o;
  if (const auto t = icd.viewpoints.targets.find("bit_carousel"); t != icd.viewpoints.targets.end())
    if (const auto pe = t->second.prior_error.find("far"); pe != t->second.prior_error.end()) {
      o.bit_carousel.prior_sigma.translation_m = pe->second.translation_m;
      o.bit_carousel.prior_sigma.rotation_rad = deg2rad(pe->second.rotation_deg);
    }
  return o;
}

std::vector<std::filesystem::path> find_capture_dirs(const std::filesystem::path& root) {
  if (!std::filesystem::is_directory(root)) throw CaptureError(root.string() + ": not a folder");
  std::vector<std::filesystem::path> out;
  if (std::filesystem::exists(root / "capture.json")) out.push_back(root);
  for (const auto& e : std::filesystem::recursive_directory_iterator(root))
    if (e.is_directory() && std::filesystem::exists(e.path() / "capture.json")) out.push_back(e.path());
  if (out.empty()) throw CaptureError(root.string() + ": no capture folders (capture.json) found");
  std::sort(out.begin(), out.end());
  return out;
}

PreprocessedCapture preprocess_capture(const Capture& c) {
  PreprocessedCapture out;
  auto t0 = Clock::now();
  std::vector<cv::Mat> frames;
  std::vector<double> exposures;
  const auto& view = c.manifest.views.at(0);
  for (size_t f = 0; f < view.frames.size(); ++f) {
    frames.push_back(load_raw(c.dir / view.frames[f].file, c.camera, "views[0].frames[" + std::to_string(f) + "]"));
    exposures.push_back(view.frames[f].exposure_us);
  }
  cv::Mat flat;
  if (c.manifest.flat_field_file) flat = load_raw(c.dir / *c.manifest.flat_field_file, c.camera, "flat_field_file");
  out.load_ms = ms_since(t0);
  t0 = Clock::now();
  try {
    preprocess::Preprocessor pre(c.camera, flat);
    pre.run(frames, exposures, out.image);
  } catch (const preprocess::PreprocessError& e) {
    throw CaptureError((c.dir / "capture.json").string() + ": views[0].frames: " + e.what());
  }
  // Saturated pixels hold only a lower bound: no edge is measured on them. Pixels dark in
  // every frame still hold the best (noisy) estimate and stay usable.
  out.invalid = out.image.flags == preprocess::kPixelSaturated;
  out.preprocess_ms = ms_since(t0);
  return out;
}

LocalizationResult localize_preprocessed(const Capture& c, const Icd& icd, const PreprocessedCapture& pre,
                                         const LocalizeOptions& opt, LocalizeDetail* detail) {
  LocalizationResult r;
  r.target = c.manifest.target;
  const auto t0 = Clock::now();
  if (c.manifest.target != "bit_carousel") {
    r.status = "failed";
    r.error = "localization is not implemented for target " + c.manifest.target + " yet";
    return r;
  }
  const auto L = bit_carousel::localize(pre.image.radiance, pre.invalid, c.camera, icd.bit_carousel,
                                        *c.manifest.prior_T_cam_target, opt.bit_carousel);
  r.status = L.status;
  r.error = L.error;
  if (L.T_cam_target) {
    r.T_cam_target = L.T_cam_target;
    r.covariance_6x6 = L.covariance;
  }
  r.glove_offset_mm = L.glove_offset_mm;
  auto& d = r.diagnostics;
  d["features_detected"] = L.detections.size();
  d["inliers"] = L.static_matches.size();
  d["hub_bolts_matched"] = L.dynamic_matches.size();
  d["reprojection_rms_px"] = L.reprojection_rms_px;
  d["chi2_per_dof"] = L.chi2_per_dof;
  d["glove_marks_matched"] = L.glove_marks.size();
  d["hub_rotation_deg_mod_spacing"] = L.hub_rotation_deg;
  d["ransac_iterations"] = L.ransac_iterations;
  d["guided_detections"] = L.guided_detections;
  d["pyramid_level"] = L.detector.pyramid_level;
  d["search_region_px"] = {L.detector.region.x, L.detector.region.y, L.detector.region.width, L.detector.region.height};
  d["pnp_variant"] = to_string(opt.bit_carousel.pnp.center_model) + ", " + to_string(opt.bit_carousel.pnp.distortion);
  if (L.T_cam_target) {
    auto sigmas = [](const Eigen::Matrix<double, 6, 6>& C) {
      nlohmann::json s = nlohmann::json::array();
      for (int i = 0; i < 6; ++i) s.push_back(std::sqrt(C(i, i)));
      return s;
    };
    // covariance_6x6 = measurement + calibration; the CRB is the measurement-only bound.
    d["crb_sigma_rotvec_rad_t_m"] = sigmas(L.crb);
    d["covariance_measurement_sigma_rotvec_rad_t_m"] = sigmas(L.covariance_measurement);
    d["covariance_calibration_sigma_rotvec_rad_t_m"] = sigmas(L.covariance_calibration);
  }
  if (L.glove_offset_mm) {
    d["glove_sigma_mm"] = {std::sqrt(L.glove_covariance_mm2(0, 0)), std::sqrt(L.glove_covariance_mm2(1, 1))};
    d["glove_calibration_sigma_mm"] = {std::sqrt(L.glove_covariance_calibration_mm2(0, 0)),
                                       std::sqrt(L.glove_covariance_calibration_mm2(1, 1))};
  }
  d["time_ms"] = {{"load", pre.load_ms}, {"preprocess", pre.preprocess_ms}, {"detect", L.detect_ms}, {"match", L.match_ms},
                  {"pose", L.pose_ms}, {"glove", L.glove_ms}};
  if (detail) {
    detail->bit_carousel = L;
    detail->localize_ms = ms_since(t0);
  }
  return r;
}

LocalizationResult localize_capture(const Capture& c, const Icd& icd, const LocalizeOptions& opt, LocalizeDetail* detail,
                                    PreprocessedCapture* pre_out) {
  if (c.manifest.target != "bit_carousel") return localize_preprocessed(c, icd, PreprocessedCapture{}, opt, detail);
  PreprocessedCapture pre = preprocess_capture(c);
  auto r = localize_preprocessed(c, icd, pre, opt, detail);
  if (pre_out) *pre_out = std::move(pre);
  return r;
}

cv::Mat bit_carousel_overlay(const PreprocessedCapture& pre, const CameraModel& cam, const BitCarouselModel& model,
                             const bit_carousel::Localization& loc) {
  cv::Mat gray;
  const cv::Mat& tm = pre.image.tonemapped;
  if (tm.depth() == CV_8U) gray = tm;
  else tm.convertTo(gray, CV_8U, 255.0);
  cv::Mat bgr;
  cv::cvtColor(gray, bgr, cv::COLOR_GRAY2BGR);
  auto pt = [](const Eigen::Vector2d& p) { return cv::Point(static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y()))); };
  const int th = std::max(1, cam.width / 800);
  // Detections (green), the RANSAC ring instance (yellow) and its matches (cyan lines).
  for (const auto& d : loc.detections) cv::circle(bgr, pt(d.center_px), static_cast<int>(d.socket_radius_px), {0, 255, 0}, th);
  for (const auto& p : loc.ring_model_px) cv::drawMarker(bgr, pt(p), {0, 255, 255}, cv::MARKER_TILTED_CROSS, 12 * th, th);
  for (const auto& [k, j] : loc.static_matches)
    if (static_cast<size_t>(k) < loc.ring_model_px.size())
      cv::line(bgr, pt(loc.ring_model_px[static_cast<size_t>(k)]), pt(loc.detections[static_cast<size_t>(j)].center_px), {255, 255, 0}, th);
  if (loc.T_cam_target) {
    // The static ring reprojected for the estimated pose (red: heads, blue: used for PnP).
    const auto stat = model.static_bolt_centers();
    for (size_t i = 0; i < stat.size(); ++i) {
      const Eigen::Vector3d p = *loc.T_cam_target * stat[i];
      if (p.z() <= 0) continue;
      const double r = 0.5 * (cam.fx + cam.fy) * model.bolt_head_radius_m / p.z();
      cv::circle(bgr, pt(project_point<double>(cam, p)), static_cast<int>(r), {0, 0, 255}, th);
    }
    for (const auto& [k, j] : loc.static_matches)
      cv::drawMarker(bgr, pt(loc.detections[static_cast<size_t>(j)].center_px), {255, 0, 0}, cv::MARKER_CROSS, 16 * th, th);
  }
  for (const auto& m : loc.glove_marks) {
    cv::drawMarker(bgr, pt(m.predicted_px), {255, 0, 255}, cv::MARKER_DIAMOND, 10 * th, th);
    cv::drawMarker(bgr, pt(m.detected_px), {0, 128, 255}, cv::MARKER_CROSS, 10 * th, th);
  }
  const std::string label = loc.status + (loc.error.empty() ? "" : ": " + loc.error);
  cv::putText(bgr, label, {20, 40 * th}, cv::FONT_HERSHEY_SIMPLEX, 0.8 * th, loc.status == "ok" ? cv::Scalar(0, 255, 0) : cv::Scalar(0, 0, 255), th);
  return bgr;
}

}  // namespace sta
