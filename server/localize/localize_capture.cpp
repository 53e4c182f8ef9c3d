#include "server/localize/localize_capture.hpp"

#include "algorithms/common/clock.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/os_container/stages.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <tuple>

namespace sta {

namespace {

using Clock = std::chrono::steady_clock;

// A raw 16-bit image of the camera's size; `where` names the file or key in the error.
void check_raw(const cv::Mat& img, const CameraModel& cam, const std::string& where) {
  if (img.type() != CV_16UC1) throw CaptureError(where + ": expected a 16-bit grayscale image");
  if (img.cols != cam.width || img.rows != cam.height)
    throw CaptureError(where + ": image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                       ", the camera model says " + std::to_string(cam.width) + "x" + std::to_string(cam.height));
}

cv::Mat load_raw(const std::filesystem::path& path, const CameraModel& cam, const std::string& key) {
  cv::Mat img = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (img.empty()) throw CaptureError(path.string() + ": " + key + ": cannot decode the image");
  if (img.type() != CV_16UC1) throw CaptureError(path.string() + ": " + key + ": expected a 16-bit grayscale PNG");
  check_raw(img, cam, path.string() + ": " + key);
  return img;
}

// Every field of the camera model: a table built for one model is reused only for an equal
// one. A field added to CameraModel belongs here.
bool same_camera(const CameraModel& a, const CameraModel& b) {
  auto fields = [](const CameraModel& c) {
    return std::tie(c.name, c.width, c.height, c.pixel_pitch_um, c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, c.p1, c.p2, c.k3,
                    c.focal_length_mm, c.f_number, c.focus_distance_m, c.diffraction_psf_sigma_px, c.bit_depth,
                    c.black_level_dn, c.full_well_e, c.gain_e_per_dn, c.read_noise_e, c.dark_current_e_per_s, c.prnu_rms,
                    c.exposure_min_us, c.exposure_max_us, c.vignetting_a1, c.vignetting_a2, c.sun_albedo1_e_per_s,
                    c.sky_fraction, c.calibration_sigma.fx, c.calibration_sigma.fy, c.calibration_sigma.cx,
                    c.calibration_sigma.cy, c.calibration_sigma.k1, c.calibration_sigma.k2);
  };
  return fields(a) == fields(b);
}

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  if (a.empty() || b.empty()) return a.empty() && b.empty();
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int r = 0; r < a.rows; ++r)
    if (std::memcmp(a.ptr(r), b.ptr(r), a.cols * a.elemSize()) != 0) return false;
  return true;
}

// The far viewpoint's prior error of `target` in arm/viewpoints.yaml, when the ICD gives one.
const PriorError* far_prior_error(const Icd& icd, const std::string& target) {
  const auto t = icd.viewpoints.targets.find(target);
  if (t == icd.viewpoints.targets.end()) return nullptr;
  const auto pe = t->second.prior_error.find("far");
  return pe == t->second.prior_error.end() ? nullptr : &pe->second;
}

}  // namespace

LocalizeOptions localize_options_from_icd(const Icd& icd) {
  LocalizeOptions o;
  if (const PriorError* pe = far_prior_error(icd, "bit_carousel")) {
    o.bit_carousel.prior_sigma.translation_m = pe->translation_m;
    o.bit_carousel.prior_sigma.rotation_rad = deg2rad(pe->rotation_deg);
  }
  // For the OS container the ICD's figure is a bound to survive (15 cm, 15 deg), not a sigma.
  if (const PriorError* pe = far_prior_error(icd, "os_container")) {
    o.os_container.prior_bound.translation_m = pe->translation_m;
    o.os_container.prior_bound.rotation_rad = deg2rad(pe->rotation_deg);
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

namespace {
preprocess::PreprocessOptions preprocess_options(int tonemap_depth) {
  preprocess::PreprocessOptions o;
  o.tonemap_depth = tonemap_depth;
  return o;
}
}  // namespace

struct PreprocessorCache::Entry {
  CameraModel camera;
  cv::Mat flat;  // a copy: the key must not change under the cache
  int tonemap_depth;
  preprocess::Preprocessor pre;
  Entry(const CameraModel& cam, const cv::Mat& flat_dn, int depth)
      : camera(cam), flat(flat_dn.clone()), tonemap_depth(depth), pre(cam, flat_dn, preprocess_options(depth)) {}
  // The same tables (camera and flat); the tonemap's depth is only the output's type.
  [[nodiscard]] bool same_tables(const CameraModel& cam, const cv::Mat& flat_dn) const {
    return same_camera(camera, cam) && same_pixels(flat, flat_dn);
  }
  [[nodiscard]] bool fits(const CameraModel& cam, const cv::Mat& flat_dn, int depth) const {
    return tonemap_depth == depth && same_tables(cam, flat_dn);
  }
};

PreprocessorCache::Lease::Lease(PreprocessorCache* cache, std::unique_ptr<Entry> entry, bool reused)
    : cache_(cache), entry_(std::move(entry)), reused_(reused) {}
PreprocessorCache::Lease::Lease(Lease&& o) noexcept : cache_(o.cache_), entry_(std::move(o.entry_)), reused_(o.reused_) {}
PreprocessorCache::Lease::~Lease() {
  if (entry_) cache_->give_back(std::move(entry_));
}
preprocess::Preprocessor& PreprocessorCache::Lease::operator*() const { return entry_->pre; }

PreprocessorCache::PreprocessorCache(size_t idle_capacity) : idle_capacity_(std::max<size_t>(1, idle_capacity)) {}
PreprocessorCache::~PreprocessorCache() = default;

PreprocessorCache::Lease PreprocessorCache::lease(const CameraModel& camera, const cv::Mat& flat_dn, int tonemap_depth) {
  {
    std::lock_guard lock(mutex_);
    for (auto it = idle_.rbegin(); it != idle_.rend(); ++it)
      if ((*it)->fits(camera, flat_dn, tonemap_depth)) {
        auto e = std::move(*it);
        idle_.erase(std::next(it).base());
        ++reused_;
        return {this, std::move(e), true};
      }
    // Another configuration: the idle ones are stale (one of the other tonemap depth is not).
    std::erase_if(idle_, [&](const auto& e) { return !e->same_tables(camera, flat_dn); });
  }
  auto e = std::make_unique<Entry>(camera, flat_dn, tonemap_depth);  // the slow part, outside the lock
  std::lock_guard lock(mutex_);
  ++built_;
  return {this, std::move(e), false};
}

void PreprocessorCache::give_back(std::unique_ptr<Entry> entry) {
  std::lock_guard lock(mutex_);
  // One returned while another configuration took over is stale too.
  if (!idle_.empty() && !idle_.back()->same_tables(entry->camera, entry->flat)) return;
  idle_.push_back(std::move(entry));
  while (idle_.size() > idle_capacity_) idle_.erase(idle_.begin());
}

PreprocessorCache::Stats PreprocessorCache::stats() const {
  std::lock_guard lock(mutex_);
  return {built_, reused_, idle_.size()};
}

CaptureImages load_capture_images(const Capture& c) {
  const auto t0 = Clock::now();
  CaptureImages im;
  const auto& view = c.manifest.views.at(0);
  for (size_t f = 0; f < view.frames.size(); ++f) {
    im.frames.push_back(load_raw(c.dir / view.frames[f].file, c.camera, "views[0].frames[" + std::to_string(f) + "]"));
    im.exposures_us.push_back(view.frames[f].exposure_us);
  }
  if (c.manifest.flat_field_file) im.flat = load_raw(c.dir / *c.manifest.flat_field_file, c.camera, "flat_field_file");
  im.load_ms = ms_since(t0);
  return im;
}

int tonemap_depth_for(const std::string& target) { return is_tag_board(target) ? CV_8U : CV_32F; }

PreprocessedCapture preprocess_images(const Capture& c, const CaptureImages& im, PreprocessorCache* cache) {
  const std::string manifest = (c.dir / "capture.json").string();
  const auto& view = c.manifest.views.at(0);
  if (im.frames.size() != view.frames.size() || im.exposures_us.size() != view.frames.size())
    throw CaptureError(manifest + ": views[0].frames: " + std::to_string(view.frames.size()) + " in the manifest, " +
                       std::to_string(im.frames.size()) + " images given");
  for (size_t f = 0; f < im.frames.size(); ++f) check_raw(im.frames[f], c.camera, manifest + ": views[0].frames[" + std::to_string(f) + "]");
  if (!im.flat.empty()) check_raw(im.flat, c.camera, manifest + ": flat_field_file");
  if (im.flat.empty() != !c.manifest.flat_field_file)
    throw CaptureError(manifest + ": flat_field_file: " + (im.flat.empty() ? "named, but no flat frame given" : "absent, but a flat frame given"));
  PreprocessedCapture out;
  out.load_ms = im.load_ms;
  const auto t0 = Clock::now();
  const int depth = tonemap_depth_for(c.manifest.target);
  try {
    if (cache) {
      const auto lease = cache->lease(c.camera, im.flat, depth);
      out.tables_ms = lease.reused() ? 0.0 : ms_since(t0);
      lease->run(im.frames, im.exposures_us, out.image);
    } else {
      preprocess::Preprocessor pre(c.camera, im.flat, preprocess_options(depth));
      out.tables_ms = ms_since(t0);
      pre.run(im.frames, im.exposures_us, out.image);
    }
  } catch (const preprocess::PreprocessError& e) {
    throw CaptureError(manifest + ": views[0].frames: " + e.what());
  }
  // Saturated pixels hold only a lower bound: no edge is measured on them. Pixels dark in
  // every frame still hold the best (noisy) estimate and stay usable.
  out.invalid = out.image.flags == preprocess::kPixelSaturated;
  out.preprocess_ms = ms_since(t0);
  return out;
}

PreprocessedCapture preprocess_capture(const Capture& c, PreprocessorCache* cache) {
  return preprocess_images(c, load_capture_images(c), cache);
}

namespace {

nlohmann::json sigmas(const Eigen::Matrix<double, 6, 6>& C) {
  nlohmann::json s = nlohmann::json::array();
  for (int i = 0; i < 6; ++i) s.push_back(std::sqrt(C(i, i)));
  return s;
}

// The localizer's stage chain as the diagnostics list it (name, ms, and the stop reason).
nlohmann::json stages_json(const StageTrace& trace) {
  nlohmann::json stages = nlohmann::json::array();
  for (const auto& s : trace.records()) {
    nlohmann::json e = {{"stage", s.name}, {"ms", s.ms}};
    if (!s.stop.empty()) e["stop"] = s.stop;
    stages.push_back(e);
  }
  return stages;
}

// The pose part every target reports alike: status, pose and covariance_6x6 (measurement +
// calibration), the fit's residual figures, and the CRB (the measurement-only bound that
// worst_sigma_over_crb reads) beside the covariance's two parts.
void adopt_pose_estimate(const PoseEstimate& L, LocalizationResult& r) {
  r.status = L.status;
  r.error = L.error;
  auto& d = r.diagnostics;
  d["reprojection_rms_px"] = L.reprojection_rms_px;
  d["chi2_per_dof"] = L.chi2_per_dof;
  if (!L.T_cam_target) return;
  r.T_cam_target = L.T_cam_target;
  r.covariance_6x6 = L.covariance;
  d["crb_sigma_rotvec_rad_t_m"] = sigmas(L.crb);
  d["covariance_measurement_sigma_rotvec_rad_t_m"] = sigmas(L.covariance_measurement);
  d["covariance_calibration_sigma_rotvec_rad_t_m"] = sigmas(L.covariance_calibration);
}

void localize_bit_carousel(const Capture& c, const Icd& icd, const PreprocessedCapture& pre, const LocalizeOptions& opt,
                           LocalizationResult& r, LocalizeDetail* detail) {
  const auto L = bit_carousel::localize(pre.image.radiance, pre.invalid, c.camera, icd.bit_carousel,
                                        *c.manifest.prior_T_cam_target, opt.bit_carousel);
  adopt_pose_estimate(L, r);
  r.glove_offset_mm = L.glove_offset_mm;
  auto& d = r.diagnostics;
  d["features_detected"] = L.detections.size();
  d["inliers"] = L.static_matches.size();
  d["hub_bolts_matched"] = L.dynamic_matches.size();
  d["glove_marks_matched"] = L.glove_marks.size();
  d["hub_rotation_deg_mod_spacing"] = L.hub_rotation_deg;
  d["ransac_iterations"] = L.ransac_iterations;
  d["guided_detections"] = L.guided_detections;
  d["pyramid_level"] = L.detector.pyramid_level;
  d["search_region_px"] = {L.detector.region.x, L.detector.region.y, L.detector.region.width, L.detector.region.height};
  d["pnp_variant"] = to_string(opt.bit_carousel.pnp.center_model) + ", " + to_string(opt.bit_carousel.pnp.distortion);
  if (L.glove_offset_mm) {
    d["glove_sigma_mm"] = {std::sqrt(L.glove_covariance_mm2(0, 0)), std::sqrt(L.glove_covariance_mm2(1, 1))};
    d["glove_calibration_sigma_mm"] = {std::sqrt(L.glove_covariance_calibration_mm2(0, 0)),
                                       std::sqrt(L.glove_covariance_calibration_mm2(1, 1))};
  }
  d["time_ms"] = {{"load", pre.load_ms}, {"preprocess", pre.preprocess_ms}, {"detect", L.detect_ms}, {"match", L.match_ms},
                  {"pose", L.pose_ms}, {"glove", L.glove_ms}};
  if (detail) detail->bit_carousel = L;
}

void localize_os_container(const Capture& c, const Icd& icd, const PreprocessedCapture& pre, const LocalizeOptions& opt,
                           LocalizationResult& r, LocalizeDetail* detail) {
  const Pose& prior = *c.manifest.prior_T_cam_target;
  if (const std::string why = os_prior_problem(icd, c.camera, prior, opt.os_container.prior_bound); !why.empty()) {
    r.status = "failed";
    r.error = why;
    return;
  }
  const auto view = os_view_context(c, icd);
  const auto L = os_container::localize(pre.image.tonemapped, pre.image.radiance, pre.invalid, c.camera, icd.os_container,
                                        prior, view, opt.os_container);
  adopt_pose_estimate(L, r);
  auto& d = r.diagnostics;
  int measured = 0;
  for (const auto& det : L.detections) measured += std::isfinite(det.sigma_px);
  nlohmann::json matched = nlohmann::json::array();
  for (const auto& [slot, j] : L.matches) matched.push_back(slot);
  d["features_detected"] = L.detections.size();
  d["slot_centres_measured"] = measured;  // refined on the edges; the rest are rough finds
  d["inliers"] = L.matches.size();
  d["matched_slots"] = matched;
  d["unexplained_slots"] = L.unexplained_slots;
  d["hypotheses"] = L.hypotheses;
  d["runner_up_cost_ratio"] = L.runner_up_cost_ratio;
  d["pyramid_level"] = L.detector.pyramid_level;
  d["edcircles_circles"] = L.detector.circles;
  d["clusters"] = L.detector.clusters;
  d["slot_candidates"] = L.detector.candidates;
  d["expected_boss_radius_px"] = {L.expected.boss_nominal_px, L.expected.boss_min_px, L.expected.boss_max_px};
  d["pnp_variant"] = to_string(opt.os_container.pnp.center_model) + ", " + to_string(opt.os_container.pnp.distortion);
  d["stages"] = stages_json(L.trace);
  d["time_ms"] = {{"load", pre.load_ms}, {"preprocess", pre.preprocess_ms}, {"detect", L.detect_ms}, {"match", L.match_ms},
                  {"pose", L.pose_ms}};
  if (detail) detail->os_container = L;
}

// Why no pose came from a tag-board capture when no layout tag was usable: what was seen
// instead (nothing, other ids, duplicates, weak decodes), named with the layout's ids.
std::string no_layout_tag_error(const TagBoardModel& model, const tag_board::DetectorStats& st) {
  std::vector<int> ids;
  for (const auto& t : model.tags) ids.push_back(t.id);
  std::string seen = st.raw == 0 ? "no tag was detected at all"
                                 : fmt::format("{} {} detected, none usable ({} of an id not in the layout, {} duplicate, {} weak)",
                                               st.raw, st.raw == 1 ? "tag was" : "tags were", st.unknown_id, st.duplicate_id, st.weak);
  return fmt::format("no {} tag of the {} layout (ids {}) found: {} (decimation {})", model.family, model.name,
                     fmt::join(ids, ", "), seen, st.decimate);
}

void localize_tag_board(const Capture& c, const Icd& icd, const PreprocessedCapture& pre, const LocalizeOptions& opt,
                        LocalizationResult& r, LocalizeDetail* detail) {
  const TagBoardModel& model = tag_board_model(icd, c.manifest.target);
  auto L = tag_board::localize(pre.image.tonemapped, pre.image.radiance, pre.invalid, c.camera, model,
                               *c.manifest.prior_T_cam_target, opt.tag_board);
  // No layout tag, no pose: a capture without one is `failed`, saying what was seen instead
  // (the localizer's own sentence, if any, after it).
  if (L.used_tags.empty()) {
    L.status = "failed";
    L.T_cam_target.reset();
    L.error = no_layout_tag_error(model, L.detector) + (L.error.empty() ? "" : " (" + L.error + ")");
  }
  adopt_pose_estimate(L, r);
  auto& d = r.diagnostics;
  nlohmann::json used_ids = nlohmann::json::array(), tags = nlohmann::json::array();
  for (int i : L.used_tags)
    if (i >= 0 && static_cast<size_t>(i) < model.tags.size()) used_ids.push_back(model.tags[static_cast<size_t>(i)].id);
  for (const auto& t : L.detections) {
    nlohmann::json corners = nlohmann::json::array();
    for (const auto& p : t.corners_px) corners.push_back({p.x(), p.y()});
    nlohmann::json e = {{"id", t.id}, {"used", t.tag_index >= 0 && t.rejected.empty()}, {"hamming", t.hamming},
                        {"decision_margin", t.decision_margin}, {"refined_on_radiance", t.refined}, {"corners_px", corners},
                        {"corner_sigma_px", t.corner_sigma_px}};
    if (t.refined) {  // the full 2x2 (undistorted px^2) per corner: [xx, xy, yy]
      nlohmann::json cov = nlohmann::json::array();
      for (const auto& C : t.corner_covariance_px) cov.push_back({C(0, 0), C(0, 1), C(1, 1)});
      e["corner_covariance_px2"] = cov;
    }
    if (t.consensus_rms_px >= 0) e["consensus_rms_px"] = t.consensus_rms_px;
    if (t.found_by_search) e["found_by_search"] = true;
    if (t.found_by_pattern) e["found_by_pattern"] = true;
    if (t.corners_from_cells) e["corners_from_cells"] = true;
    if (!t.rejected.empty()) e["ignored"] = t.rejected;
    if (!t.refine_failure.empty()) e["refine_failure"] = t.refine_failure;  // libapriltag's corners kept, and why
    tags.push_back(e);
  }
  const auto& st = L.detector;
  d["tags_detected"] = st.raw;
  d["tags_used"] = L.used_tags.size();
  d["used_tag_ids"] = used_ids;
  d["tags_ignored"] = {{"unknown_id", st.unknown_id}, {"duplicate_id", st.duplicate_id}, {"weak", st.weak}};
  d["decimation"] = st.decimate;
  d["tags_found_by_search"] = st.found_by_search;
  d["tags_found_by_pattern"] = st.found_by_pattern;
  d["expected_tag_px"] = {st.expected_tag_px_min, st.expected_tag_px_max};
  // null when there is no rival planar minimum (several tags, or one tag in strong perspective:
  // the flipped starts refine into the chosen pose), with the reason beside it.
  if (L.ambiguity_cost_ratio > 0) {
    d["ambiguity_cost_ratio"] = L.ambiguity_cost_ratio;
  } else {
    d["ambiguity_cost_ratio"] = nullptr;
    d["ambiguity"] = "no rival planar minimum: the flipped starts refined into the chosen pose";
  }
  // The board's cell pattern where the corners could not decide (tags disagreeing, a planar flip).
  if (L.arbitration_score > 0 || L.arbitration_rival_score > 0)
    d["pattern_arbitration"] = {{"score", L.arbitration_score}, {"rival_score", L.arbitration_rival_score}};
  if (L.flip_scores[0] > 0 || L.flip_scores[1] > 0)
    d["pattern_flip_scores"] = {L.flip_scores[0], L.flip_scores[1]};
  d["tags"] = tags;  // every detection: corners (OpenCV pixel convention) and their 1-sigma per axis
  d["stages"] = stages_json(L.trace);
  d["time_ms"] = {{"load", pre.load_ms}, {"preprocess", pre.preprocess_ms}, {"detect", L.detect_ms}, {"refine", L.refine_ms},
                  {"pose", L.pose_ms}};
  if (detail) detail->tag_board = std::move(L);
}

}  // namespace

bool is_tag_board(const std::string& target) { return target == "os_lid" || target == "workbench"; }

const TagBoardModel& tag_board_model(const Icd& icd, const std::string& target) {
  if (target == "os_lid") return icd.os_lid;
  if (target == "workbench") return icd.workbench;
  throw std::invalid_argument("tag_board_model: " + target + " is not a tag board (os_lid, workbench)");
}

std::optional<std::array<Eigen::Vector2d, 4>> tag_corners_image(const CameraModel& cam, const TagMarker& tag, const Pose& T_cam_target) {
  std::array<Eigen::Vector2d, 4> q;
  const auto corners = tag_board::tag_corners_target(tag);
  for (size_t k = 0; k < 4; ++k) {
    const Eigen::Vector3d p = T_cam_target * corners[k];
    if (p.z() <= 0) return std::nullopt;
    q[k] = project_point<double>(cam, p);
  }
  return q;
}

bool has_localizer(const std::string& target) {
  return target == "bit_carousel" || target == "os_container" || is_tag_board(target);
}

os_container::ViewContext os_view_context(const Capture& c, const Icd& icd) {
  os_container::ViewContext v;
  v.served_slot = c.manifest.slot;
  v.occupied = c.manifest.occupied_slots;
  if (icd.hand_eye.grasped_tube_radius_m > 0) v.held_tube = os_container::held_tube_in_camera(icd.hand_eye);
  return v;
}

std::string os_prior_problem(const Icd& icd, const CameraModel& cam, const Pose& prior, const os_container::PriorBound& bound) {
  const Eigen::Vector3d o = prior.translation();
  if (o.z() <= 0) return "the prior puts the OS container behind the camera: not an OS container view";
  // The face's normal against the line of sight to its centre: every OS viewpoint looks at the
  // face within about 11 deg (close, outer slot), 26 deg with the bound's rotation.
  const double facing = rad2deg(std::acos(std::clamp(-prior.linear().col(2).dot(o.normalized()), -1.0, 1.0)));
  if (facing > 60.0)
    return fmt::format("the prior turns the OS container face {:.0f} deg away from the camera (an OS view is within 60 deg): "
                       "not an OS container view", facing);
  // Camera-to-face distances of the viewpoints: the tool point (the held tube's tip) in the
  // camera frame, plus each viewpoint's distance.
  if (const auto tv = icd.viewpoints.targets.find("os_container"); tv != icd.viewpoints.targets.end() && !tv->second.named.empty()) {
    double tip_z = 0.0;
    if (const auto tool = icd.hand_eye.tools.find(tv->second.tool); tool != icd.hand_eye.tools.end())
      tip_z = (icd.hand_eye.T_flange_cam.inverse() * tool->second.T_flange_tool).translation().z();
    double lo = 1e9, hi = 0;
    for (const auto& [name, vp] : tv->second.named) {
      lo = std::min(lo, tip_z + vp.distance_m);
      hi = std::max(hi, tip_z + vp.distance_m);
    }
    const double margin = 2.0 * bound.translation_m;
    if (o.z() < lo - margin || o.z() > hi + margin)
      return fmt::format("the prior puts the OS container face {:.3f} m from the camera, more than twice the prior's bound "
                         "({:.2f} m) outside the viewpoints' {:.3f}-{:.3f} m: not an OS container view",
                         o.z(), bound.translation_m, lo, hi);
  }
  // The face's image grown by what the bound's translation can move it (pinhole: a prior far
  // off axis is judged without the distortion polynomial's behaviour out there).
  const double f = 0.5 * (cam.fx + cam.fy);
  const double reach = f * (icd.os_container.face_radius_m + bound.translation_m) / o.z();
  const double u = cam.cx + f * o.x() / o.z(), v = cam.cy + f * o.y() / o.z();
  if (u < -reach || v < -reach || u > cam.width - 1 + reach || v > cam.height - 1 + reach)
    return fmt::format("the prior puts the OS container face at pixel ({:.0f}, {:.0f}), out of the {}x{} frame by more than "
                       "the prior's bound allows: not an OS container view", u, v, cam.width, cam.height);
  return {};
}

LocalizationResult localize_preprocessed(const Capture& c, const Icd& icd, const PreprocessedCapture& pre,
                                         const LocalizeOptions& opt, LocalizeDetail* detail) {
  LocalizationResult r;
  r.target = c.manifest.target;
  const auto t0 = Clock::now();
  if (c.manifest.target == "bit_carousel") {
    localize_bit_carousel(c, icd, pre, opt, r, detail);
  } else if (c.manifest.target == "os_container") {
    localize_os_container(c, icd, pre, opt, r, detail);
  } else if (is_tag_board(c.manifest.target)) {
    localize_tag_board(c, icd, pre, opt, r, detail);
  } else {
    r.status = "failed";
    r.error = "localization is not implemented for target " + c.manifest.target + " yet";
    return r;
  }
  if (detail) detail->localize_ms = ms_since(t0);
  return r;
}

LocalizationResult localize_images(const Capture& c, const CaptureImages& images, const Icd& icd, const LocalizeOptions& opt,
                                   PreprocessorCache* cache, LocalizeDetail* detail, PreprocessedCapture* pre_out) {
  if (!has_localizer(c.manifest.target)) return localize_preprocessed(c, icd, PreprocessedCapture{}, opt, detail);
  PreprocessedCapture pre = preprocess_images(c, images, cache);
  auto r = localize_preprocessed(c, icd, pre, opt, detail);
  if (pre_out) *pre_out = std::move(pre);
  return r;
}

LocalizationResult localize_capture(const Capture& c, const Icd& icd, const LocalizeOptions& opt, LocalizeDetail* detail,
                                    PreprocessedCapture* pre_out, PreprocessorCache* cache) {
  if (!has_localizer(c.manifest.target)) return localize_preprocessed(c, icd, PreprocessedCapture{}, opt, detail);
  return localize_images(c, load_capture_images(c), icd, opt, cache, detail, pre_out);
}

std::optional<double> worst_sigma_over_crb(const LocalizationResult& r) {
  const auto it = r.diagnostics.find("crb_sigma_rotvec_rad_t_m");
  if (!r.covariance_6x6 || it == r.diagnostics.end() || !it->is_array() || it->size() != 6) return std::nullopt;
  double worst = 0.0;
  for (size_t i = 0; i < 6; ++i) {
    const auto k = static_cast<Eigen::Index>(i);
    worst = std::max(worst, std::sqrt((*r.covariance_6x6)(k, k)) / (*it)[i].get<double>());
  }
  return worst;
}

namespace {

cv::Point overlay_pt(const Eigen::Vector2d& p) {
  return {static_cast<int>(std::lround(p.x())), static_cast<int>(std::lround(p.y()))};
}

// The tonemapped view 0 as 8-bit BGR: what every overlay draws on.
cv::Mat overlay_base(const PreprocessedCapture& pre) {
  cv::Mat gray;
  const cv::Mat& tm = pre.image.tonemapped;
  if (tm.depth() == CV_8U) gray = tm;
  else tm.convertTo(gray, CV_8U, 255.0);
  cv::Mat bgr;
  cv::cvtColor(gray, bgr, cv::COLOR_GRAY2BGR);
  return bgr;
}

void overlay_label(cv::Mat& bgr, const std::string& status, const std::string& error, int th) {
  const std::string label = status + (error.empty() ? "" : ": " + error);
  cv::putText(bgr, label, {20, 40 * th}, cv::FONT_HERSHEY_SIMPLEX, 0.8 * th, status == "ok" ? cv::Scalar(0, 255, 0) : cv::Scalar(0, 0, 255), th);
}

}  // namespace

cv::Mat bit_carousel_overlay(const PreprocessedCapture& pre, const CameraModel& cam, const BitCarouselModel& model,
                             const bit_carousel::Localization& loc) {
  cv::Mat bgr = overlay_base(pre);
  const auto pt = overlay_pt;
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
  overlay_label(bgr, loc.status, loc.error, th);
  return bgr;
}


cv::Mat os_container_overlay(const PreprocessedCapture& pre, const CameraModel& cam, const OsContainerModel& model,
                             const os_container::ViewContext& view, const os_container::Localization& loc) {
  cv::Mat bgr = overlay_base(pre);
  const auto pt = overlay_pt;
  const int th = std::max(1, cam.width / 800);
  const double f = 0.5 * (cam.fx + cam.fy);
  // The held tube's outline (magenta): the hull of points on its surface (a convex solid).
  if (view.held_tube) {
    const auto& tube = *view.held_tube;
    const Eigen::Vector3d axis = tube.to_cam - tube.from_cam;
    const Eigen::Vector3d u = axis.normalized();
    const Eigen::Vector3d a = u.unitOrthogonal(), b = u.cross(a);
    std::vector<cv::Point> pts, hull;
    for (int k = 0; k <= 20; ++k)
      for (int m = 0; m < 36; ++m) {
        const double phi = 2.0 * M_PI * m / 36.0;
        const Eigen::Vector3d p = tube.from_cam + axis * (k / 20.0) + tube.radius_m * (std::cos(phi) * a + std::sin(phi) * b);
        if (p.z() > 0.01) pts.push_back(pt(project_point<double>(cam, p)));
      }
    if (pts.size() >= 3) {
      cv::convexHull(pts, hull);
      cv::polylines(bgr, hull, true, {255, 0, 255}, th);
    }
  }
  // Detections: the cluster's largest circle (yellow), measured centres crossed (green).
  for (const auto& d : loc.detections) {
    cv::circle(bgr, pt(d.rough_px), static_cast<int>(std::lround(d.radius_px)), {0, 255, 255}, th);
    if (std::isfinite(d.sigma_px)) cv::drawMarker(bgr, pt(d.center_px), {0, 255, 0}, cv::MARKER_CROSS, 12 * th, th);
  }
  if (loc.T_cam_target) {
    const Pose& T = *loc.T_cam_target;
    // The model reprojected for the estimate: every boss (red) with its index, the distractor
    // bolts (orange); matches joined to their detection (cyan); unexplained slots crossed (blue).
    for (int i = 0; i < model.slot_count(); ++i) {
      const Eigen::Vector3d p = T * model.slot_center(i);
      if (p.z() <= 0) continue;
      const Eigen::Vector2d q = project_point<double>(cam, p);
      cv::circle(bgr, pt(q), static_cast<int>(std::lround(f * model.chamfer_radius_m / p.z())), {0, 0, 255}, th);
      cv::putText(bgr, std::to_string(i), pt(q + Eigen::Vector2d(f * model.chamfer_radius_m / p.z(), 0)), cv::FONT_HERSHEY_SIMPLEX,
                  0.5 * th, {0, 0, 255}, th);
    }
    for (const Eigen::Vector3d& c : os_container::distractor_bolt_centers(model)) {
      const Eigen::Vector3d p = T * c;
      if (p.z() > 0)
        cv::circle(bgr, pt(project_point<double>(cam, p)), static_cast<int>(std::lround(f * model.distractor_head_radius_m / p.z())),
                   {0, 128, 255}, th);
    }
    for (const auto& [slot, j] : loc.matches) {
      const Eigen::Vector3d p = T * model.slot_center(slot);
      if (p.z() > 0 && static_cast<size_t>(j) < loc.detections.size())
        cv::line(bgr, pt(project_point<double>(cam, p)), pt(loc.detections[static_cast<size_t>(j)].center_px), {255, 255, 0}, th);
    }
    for (int slot : loc.unexplained_slots) {
      const Eigen::Vector3d p = T * model.slot_center(slot);
      if (p.z() > 0) cv::drawMarker(bgr, pt(project_point<double>(cam, p)), {255, 0, 0}, cv::MARKER_TILTED_CROSS, 24 * th, 2 * th);
    }
  }
  overlay_label(bgr, loc.status, loc.error, th);
  return bgr;
}

cv::Mat tag_board_overlay(const PreprocessedCapture& pre, const CameraModel& cam, const TagBoardModel& model,
                          const tag_board::Localization& loc) {
  cv::Mat bgr = overlay_base(pre);
  const auto pt = overlay_pt;
  const int th = std::max(1, cam.width / 800);
  auto outline = [&](const std::array<Eigen::Vector2d, 4>& q, const cv::Scalar& col) {
    std::vector<cv::Point> poly;
    for (const auto& p : q) poly.push_back(pt(p));
    cv::polylines(bgr, poly, true, col, th);
  };
  // The layout reprojected for the estimate (red; corner 0 circled, the id at the centre).
  if (loc.T_cam_target) {
    for (const TagMarker& t : model.tags) {
      const auto image = tag_corners_image(cam, t, *loc.T_cam_target);
      if (!image) continue;
      const auto& q = *image;
      outline(q, {0, 0, 255});
      cv::circle(bgr, pt(q[0]), 6 * th, {0, 0, 255}, th);
      const Eigen::Vector2d centre = 0.25 * (q[0] + q[1] + q[2] + q[3]);
      cv::putText(bgr, std::to_string(t.id), pt(centre), cv::FONT_HERSHEY_SIMPLEX, 0.8 * th, {0, 0, 255}, th);
    }
  }
  // Detections: used (green) or ignored (orange, with the reason); corners crossed, the id.
  for (const auto& d : loc.detections) {
    const bool used = d.tag_index >= 0 && d.rejected.empty();
    const cv::Scalar col = used ? cv::Scalar(0, 255, 0) : cv::Scalar(0, 140, 255);
    outline(d.corners_px, col);
    for (const auto& p : d.corners_px) cv::drawMarker(bgr, pt(p), col, cv::MARKER_CROSS, 14 * th, th);
    const std::string label = "id " + std::to_string(d.id) + (used ? "" : " ignored: " + d.rejected);
    cv::putText(bgr, label, pt(d.corners_px[3] + Eigen::Vector2d(0, -10.0 * th)), cv::FONT_HERSHEY_SIMPLEX, 0.7 * th, col, th);
  }
  overlay_label(bgr, loc.status, loc.error, th);
  return bgr;
}

cv::Mat localization_overlay(const PreprocessedCapture& pre, const Capture& capture, const Icd& icd, const LocalizeDetail& detail) {
  if (detail.bit_carousel) return bit_carousel_overlay(pre, capture.camera, icd.bit_carousel, *detail.bit_carousel);
  if (detail.os_container)
    return os_container_overlay(pre, capture.camera, icd.os_container, os_view_context(capture, icd), *detail.os_container);
  if (detail.tag_board)
    return tag_board_overlay(pre, capture.camera, tag_board_model(icd, capture.manifest.target), *detail.tag_board);
  return {};
}

}  // namespace sta
