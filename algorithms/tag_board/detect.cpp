// Tag detection: libapriltag tag36h11 on the tonemapped image, its corners moved to the
// OpenCV pixel convention once, here, and every detection classified against the layout.
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/tag_board/stages.hpp"

#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <utility>

namespace sta::tag_board {

namespace {

// tag36h11: the black square is 8 cells across (width_at_border), the data 6x6 inside a
// one-cell black ring.
constexpr int kCellsAcross = 8;

}  // namespace

std::array<Eigen::Vector3d, 4> tag_corners_target(const TagMarker& tag) {
  // libapriltag's p[0..3] on an upright tag (top edge toward +y): bottom-left, bottom-right,
  // top-right, top-left, counter-clockwise as seen from the camera in front of the face.
  const double h = tag.size_m / 2;
  const Eigen::Vector3d& c = tag.center_m;
  return {c + Eigen::Vector3d(-h, -h, 0), c + Eigen::Vector3d(h, -h, 0), c + Eigen::Vector3d(h, h, 0),
          c + Eigen::Vector3d(-h, h, 0)};
}

namespace detail {

ExpectedTags expected_tags(const CameraModel& cam, const TagBoardModel& model, const Pose& prior) {
  ExpectedTags e;
  const double pixel_box2 = 1.0 / 12.0;
  for (const TagMarker& t : model.tags) {
    const auto c = tag_corners_target(t);
    double edge = 0;
    bool in_front = true;
    std::array<Eigen::Vector2d, 4> px;
    px.fill(Eigen::Vector2d::Zero());
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector3d p = prior * c[static_cast<size_t>(k)];
      in_front &= p.z() > 1e-6;
      if (in_front) px[static_cast<size_t>(k)] = project_point<double>(cam, p);
    }
    if (in_front)
      for (int k = 0; k < 4; ++k) edge += (px[static_cast<size_t>(k)] - px[static_cast<size_t>((k + 1) % 4)]).norm() / 4;
    e.edge_px.push_back(in_front ? edge : 0.0);
    const double z = std::max(1e-3, (prior * t.center_m).z());
    // A uniform defocus disc of diameter D has sigma D/4 per axis.
    const double defocus = cam.f_number > 0 && cam.pixel_pitch_um > 0 ? cam.defocus_blur_px(z) / 4 : 0.0;
    e.blur_px.push_back(std::sqrt(defocus * defocus + cam.diffraction_psf_sigma_px * cam.diffraction_psf_sigma_px + pixel_box2));
  }
  bool any = false;
  for (const double v : e.edge_px) {
    if (v <= 0) continue;
    e.edge_px_min = any ? std::min(e.edge_px_min, v) : v;
    e.edge_px_max = any ? std::max(e.edge_px_max, v) : v;
    any = true;
  }
  return e;
}

int choose_decimation(const ExpectedTags& e, const DetectorOptions& opt) {
  if (opt.decimate > 0) return opt.decimate;
  if (e.edge_px_min <= 0 || opt.min_decimated_tag_px <= 0) return 1;
  return std::clamp(static_cast<int>(std::floor(e.edge_px_min / opt.min_decimated_tag_px)), 1, 8);
}

std::string input_problem(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                          const TagBoardModel& model, const DetectorOptions& opt) {
  if (tonemapped.empty()) return "the tonemapped image is empty";
  if (tonemapped.type() != CV_8UC1 && tonemapped.type() != CV_32FC1)
    return "the tonemapped image must be one channel of CV_8U or CV_32F";
  if (cam.width > 0 && (tonemapped.cols != cam.width || tonemapped.rows != cam.height))
    return "the tonemapped image is " + std::to_string(tonemapped.cols) + "x" + std::to_string(tonemapped.rows) +
           " but the camera model is " + std::to_string(cam.width) + "x" + std::to_string(cam.height);
  if (cam.fx <= 0 || cam.fy <= 0) return "the camera model has no focal length";
  if (opt.refine_on_radiance) {
    if (radiance.empty()) return "the radiance image is empty (the corner refinement needs it)";
    if (radiance.type() != CV_32FC1) return "the radiance image must be one channel of CV_32F";
    if (radiance.size() != tonemapped.size()) return "the radiance image is not the size of the tonemapped image";
  }
  if (!invalid.empty() && (invalid.type() != CV_8UC1 || invalid.size() != tonemapped.size()))
    return "the invalid-pixel mask must be CV_8U and the size of the image";
  if (model.family != "tag36h11") return "tag family '" + model.family + "' is not supported (tag36h11 only)";
  if (model.tags.empty()) return "the layout '" + model.name + "' has no tags";
  for (const TagMarker& t : model.tags)
    if (!(t.size_m > 0)) return "layout '" + model.name + "' tag " + std::to_string(t.id) + " has a non-positive size";
  if (opt.max_hamming < 0 || opt.max_hamming > 3) return "max_hamming must be 0..3";
  if (opt.search_pattern) {
    if (!(opt.pattern_rotation_range_deg >= 0 && opt.pattern_rotation_range_deg <= 45))
      return "pattern_rotation_range_deg must be 0..45";
    if (!(opt.pattern_scale_range >= 0 && opt.pattern_scale_range < 0.5)) return "pattern_scale_range must be in [0, 0.5)";
    if (!(opt.pattern_rotation_step_deg > 0)) return "pattern_rotation_step_deg must be positive";
    if (!(opt.pattern_scale_step > 0)) return "pattern_scale_step must be positive";
  }
  return {};
}

AprilTagDetector::AprilTagDetector(const DetectorOptions& opt) : family_(tag36h11_create()), td_(apriltag_detector_create()) {
  apriltag_detector_add_family_bits(td_, family_, opt.max_hamming);
  td_->nthreads = 1;
  td_->quad_sigma = 0.0f;
  td_->refine_edges = opt.refine_edges;
}

AprilTagDetector::~AprilTagDetector() {
  apriltag_detector_destroy(td_);
  tag36h11_destroy(family_);
}

std::vector<TagDetection> AprilTagDetector::detect(const cv::Mat& img8, int decimate, const cv::Point& offset) {
  cv::Mat part = img8;
  if (!part.isContinuous()) part = part.clone();
  td_->quad_decimate = static_cast<float>(decimate);
  image_u8_t im{part.cols, part.rows, static_cast<int32_t>(part.step), part.data};
  const std::unique_ptr<zarray_t, void (*)(zarray_t*)> dets(apriltag_detector_detect(td_, &im), apriltag_detections_destroy);
  std::vector<TagDetection> out;
  for (int i = 0; i < zarray_size(dets.get()); ++i) {
    apriltag_detection_t* d = nullptr;
    zarray_get(dets.get(), i, &d);
    TagDetection t;
    t.id = d->id;
    t.hamming = d->hamming;
    t.decision_margin = d->decision_margin;
    // libapriltag puts pixel centres at 0.5 (apriltag #121); OpenCV and the ICD at 0.
    for (int k = 0; k < 4; ++k)
      t.corners_px[static_cast<size_t>(k)] = Eigen::Vector2d(d->p[k][0] - 0.5 + offset.x, d->p[k][1] - 0.5 + offset.y);
    t.corner_sigma_px.fill(kDetectorCornerSigmaPx);
    out.push_back(t);
  }
  return out;
}

namespace {

cv::Mat to_8bit(const cv::Mat& tonemapped) {
  cv::Mat img8;
  if (tonemapped.type() == CV_8UC1) {
    img8 = tonemapped;
  } else {
    tonemapped.convertTo(img8, CV_8U, 255.0);
  }
  return img8;
}

}  // namespace

std::vector<TagDetection> find_tags(AprilTagDetector& detector, const cv::Mat& tonemapped, const CameraModel& cam,
                                    const TagBoardModel& model, const ExpectedTags& expected, const DetectorOptions& opt,
                                    DetectorStats& stats) {
  (void)cam;
  stats = DetectorStats{};
  stats.decimate = choose_decimation(expected, opt);
  stats.expected_tag_px_min = expected.edge_px_min;
  stats.expected_tag_px_max = expected.edge_px_max;
  const cv::Mat img8 = to_8bit(tonemapped);
  std::vector<TagDetection> out = detector.detect(img8, stats.decimate);
  stats.raw = static_cast<int>(out.size());
  classify_detections(out, model, opt, stats);
  return out;
}

void classify_detections(std::vector<TagDetection>& out, const TagBoardModel& model, const DetectorOptions& opt,
                         DetectorStats& stats) {
  stats.used = stats.unknown_id = stats.duplicate_id = stats.weak = 0;
  std::map<int, int> index_of_id;
  for (size_t i = 0; i < model.tags.size(); ++i) index_of_id[model.tags[i].id] = static_cast<int>(i);
  std::map<int, int> seen;  // strong decodes of layout ids
  for (auto& t : out) {
    t.tag_index = -1;
    t.rejected.clear();
    if (t.decision_margin < opt.min_decision_margin) {
      t.rejected = "weak decode (decision margin " + std::to_string(std::lround(t.decision_margin)) + ")";
      ++stats.weak;
    } else if (!index_of_id.contains(t.id)) {
      t.rejected = "id " + std::to_string(t.id) + " is not in layout " + model.name;
      ++stats.unknown_id;
    } else {
      ++seen[t.id];
    }
  }
  for (auto& t : out) {
    if (!t.rejected.empty()) continue;
    if (seen[t.id] > 1) {
      t.rejected = "id " + std::to_string(t.id) + " seen " + std::to_string(seen[t.id]) + " times";
      ++stats.duplicate_id;
      continue;
    }
    t.tag_index = index_of_id[t.id];
    ++stats.used;
  }
}

cv::Mat log_radiance_8bit(const cv::Mat& radiance, const cv::Rect& roi) {
  cv::Mat r = radiance(roi), lg;
  double lo = 0, hi = 0;
  cv::minMaxLoc(r, &lo, &hi);
  // Down to 1e-4 of the region's brightest: below that is noise (and non-positive pixels).
  const double floor = std::max(hi * 1e-4, 1e-12);
  cv::max(r, floor, lg);
  cv::log(lg, lg);
  cv::minMaxLoc(lg, &lo, &hi);
  cv::Mat out;
  lg.convertTo(out, CV_8U, hi > lo ? 255.0 / (hi - lo) : 1.0, hi > lo ? -255.0 * lo / (hi - lo) : 0.0);
  return out;
}

void append_found(std::vector<TagDetection>& dets, TagDetection t, int tag_index, DetectorStats& stats) {
  t.found_by_search = true;
  t.tag_index = tag_index;
  dets.push_back(std::move(t));
  ++stats.raw;
  ++stats.used;
  ++stats.found_by_search;
}

int search_missing_tags(AprilTagDetector& detector, std::vector<TagDetection>& dets, const cv::Mat& tonemapped,
                        const cv::Mat& radiance,
                        const CameraModel& cam,
                        const TagBoardModel& model, const Pose& guide, double margin_edges, const DetectorOptions& opt,
                        DetectorStats& stats) {
  if (!opt.search_missing) return 0;
  std::vector<bool> seen(model.tags.size(), false);
  for (const auto& d : dets)  // any strong decode of a layout id, used or not (a duplicate stays a duplicate)
    for (size_t i = 0; i < model.tags.size(); ++i)
      if (d.id == model.tags[i].id && d.decision_margin >= opt.min_decision_margin) seen[i] = true;
  const cv::Size frame = tonemapped.size();
  int found = 0;
  for (size_t i = 0; i < model.tags.size(); ++i) {
    if (seen[i]) continue;
    const auto c = tag_corners_target(model.tags[i]);
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300, edge = 0;
    bool ok = true;
    std::array<Eigen::Vector2d, 4> q;
    q.fill(Eigen::Vector2d::Zero());
    for (size_t k = 0; k < 4 && ok; ++k) {
      const Eigen::Vector3d p = guide * c[k];
      ok = p.z() > 1e-6;
      if (ok) q[k] = project_point<double>(cam, p);
    }
    if (!ok) continue;
    for (size_t k = 0; k < 4; ++k) {
      x0 = std::min(x0, q[k].x()), x1 = std::max(x1, q[k].x());
      y0 = std::min(y0, q[k].y()), y1 = std::max(y1, q[k].y());
      edge += (q[k] - q[(k + 1) % 4]).norm() / 4;
    }
    // The whole tag (black square and its white cell) must be in the image to be decoded.
    if (x0 < 0 || y0 < 0 || x1 > frame.width - 1 || y1 > frame.height - 1) continue;
    const double m = margin_edges * edge + edge / 4;
    const cv::Rect roi = cv::Rect(static_cast<int>(std::floor(x0 - m)), static_cast<int>(std::floor(y0 - m)),
                                  static_cast<int>(std::ceil(x1 - x0 + 2 * m)), static_cast<int>(std::ceil(y1 - y0 + 2 * m))) &
                         cv::Rect(0, 0, frame.width, frame.height);
    if (roi.width < 16 || roi.height < 16) continue;
    // A finer decimation than the first pass: a shadow edge or an occluder across the white
    // cell breaks the quad at the coarse one.
    const int dec = std::clamp(static_cast<int>(std::floor(edge / opt.search_decimated_tag_px)), 1, 8);
    // On the region alone (its 8 bits only: converting the whole frame again cost more than
    // the search), corners back in frame pixels.
    auto seek = [&](const cv::Mat& crop8, int decimate) {
      for (TagDetection& t : detector.detect(crop8, decimate, roi.tl())) {
        if (t.id != model.tags[i].id || t.decision_margin < opt.min_decision_margin) continue;
        append_found(dets, t, static_cast<int>(i), stats);
        ++found;
        return true;
      }
      return false;
    };
    if (seek(to_8bit(tonemapped(roi)), dec)) continue;
    // The log radiance at this decimation and the next coarser one (which merged the broken
    // border of a shadow-crossed tag on tag-dev, os_lid close seed 48).
    if (!radiance.empty() && radiance.type() == CV_32FC1 && radiance.size() == frame) {
      const cv::Mat lg = log_radiance_8bit(radiance, roi);
      for (const int d : {dec, dec + 1})
        if (seek(lg, d)) break;
    }
  }
  return found;
}

void refine_detections(std::vector<TagDetection>& dets, const cv::Mat& radiance, const cv::Mat& invalid,
                       const CameraModel& cam, const TagBoardModel& model, const ExpectedTags& expected) {
  (void)model;
  const CornerRefineOptions ro;
  for (auto& t : dets) {
    if (t.tag_index < 0) continue;
    const double blur = expected.blur_px[static_cast<size_t>(t.tag_index)];
    const auto r = refine_tag_corners(radiance, invalid, cam, t.corners_px, kCellsAcross, blur, ro, &t.refine_failure);
    if (!r) {
      if (t.refine_failure != "the tag is too small for the edge fit") t.corner_sigma_px.fill(kSuspectCornerSigmaPx);
      continue;
    }
    t.refine_failure.clear();
    for (size_t k = 0; k < 4; ++k) {
      t.corners_px[k] = r->corners_px[k];
      t.corner_covariance_px[k] = r->corner_covariance[k];
      t.corner_sigma_px[k] = std::sqrt(std::max(0.0, r->corner_covariance[k].trace() / 2));
    }
    t.refined = true;
  }
}

void add_pattern_tags(std::vector<TagDetection>& dets, const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                      const TagBoardModel& model, const Pose& prior, const ExpectedTags& expected, const DetectorOptions& opt,
                      DetectorStats& stats) {
  std::vector<TagDetection> found;
  search_pattern_tags(found, radiance, cam, model, prior, opt, stats);
  refine_detections(found, radiance, invalid, cam, model, expected);
  auto reads_as_code = [&](const TagDetection& f) {
    const auto pr = read_pattern_at(radiance, cam, f.id, f.corners_px);
    return pr && pr->data_errors <= kMaxDataErrors && pr->ring_errors <= kMaxRingErrors;
  };
  for (TagDetection& f : found) {
    // The refined quad must still read as the tag: an edge fit that locked onto a cell edge
    // or a shadow line would not.
    if (f.refined && !reads_as_code(f)) {
      f.refined = false;
      f.refine_failure = "the refined corners do not read as its code";
      f.corner_sigma_px.fill(kSuspectCornerSigmaPx);
      f.corner_covariance_px.fill(Eigen::Matrix2d::Zero());
    }
    // Its border edges could not be fitted (a rod's shadow along one, a covered or saturated
    // edge): the corners from every cell edge of its pattern, if they read as its code.
    if (!f.refined) {
      std::string why;
      const auto r = fit_tag_from_cells(radiance, invalid, cam, f.id, f.corners_px, &why);
      TagDetection g = f;
      if (r) {
        for (size_t k = 0; k < 4; ++k) {
          g.corners_px[k] = r->corners_px[k];
          g.corner_covariance_px[k] = r->corner_covariance[k];
          g.corner_sigma_px[k] = std::sqrt(std::max(0.0, r->corner_covariance[k].trace() / 2));
        }
        g.refined = true;
        g.corners_from_cells = true;
        g.refine_failure.clear();
      }
      if (r && reads_as_code(g)) f = g;
      else f.refine_failure += r ? "; the cell-edge fit's corners do not read as its code" : "; " + why;
    }
    // The same tag as libapriltag found it, its edges not fitted (its quad bent by what lies
    // on it): the pattern's read replaces it.
    for (TagDetection& d : dets)
      if (d.tag_index == f.tag_index && d.tag_index >= 0) {
        d.tag_index = -1;
        d.rejected = "replaced by the pattern search's read of the same tag";
        --stats.used;
      }
    dets.push_back(f);
  }
}

}  // namespace detail

std::vector<TagDetection> detect_tags(const cv::Mat& tonemapped, const cv::Mat& radiance, const cv::Mat& invalid,
                                      const CameraModel& cam, const TagBoardModel& model, const Pose& prior_T_cam_target,
                                      const DetectorOptions& opt, DetectorStats* stats) {
  if (const std::string why = detail::input_problem(tonemapped, radiance, invalid, cam, model, opt); !why.empty())
    throw std::invalid_argument("detect_tags: " + why);
  const auto expected = detail::expected_tags(cam, model, prior_T_cam_target);
  DetectorStats s;
  detail::AprilTagDetector detector(opt);
  auto dets = detail::find_tags(detector, tonemapped, cam, model, expected, opt, s);
  detail::search_missing_tags(detector, dets, tonemapped, radiance, cam, model, prior_T_cam_target, detail::kSearchMarginPriorEdges, opt, s);
  if (opt.refine_on_radiance) {
    detail::refine_detections(dets, radiance, invalid, cam, model, expected);
    if (opt.search_pattern && std::none_of(dets.begin(), dets.end(), [](const TagDetection& d) { return d.tag_index >= 0 && d.refined; }))
      detail::add_pattern_tags(dets, radiance, invalid, cam, model, prior_T_cam_target, expected, opt, s);
  }
  if (stats) *stats = s;
  return dets;
}

}  // namespace sta::tag_board
