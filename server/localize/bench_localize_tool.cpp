// sta bench-localize CAPTURE_DIR...: detection-to-result time (preprocessing excluded) at one
// thread and at all threads, per stage - Bit Carousel: detect, match, pose, glove (goal 30 ms);
// OS container: detect, fit (model fit and assignment), pose (goal 120 ms); tag boards
// (os_lid, workbench): detect, refine (corners on the radiance), pose (goal 30 ms) - as
// ratios to the goal and to a reference measured on the same frame in the same run (the
// detector's image stage as plain OpenCV calls, one thread). The ratio to the reference
// follows a regression on any CPU; the milliseconds alone also move with the CPU and the
// load. On a tag capture the same run also times OpenCV's ArUco detector (cv::aruco,
// DICT_APRILTAG_36h11, sub-pixel corner refinement, one thread) on the same tonemapped
// frame, and compares both detectors' corners with the truth's projection of the layout.
#include "server/localize/localize_capture.hpp"
#include "server/bench/bench_clock.hpp"
#include "server/bench/cpu_info.hpp"
#include "server/tools.hpp"

#include "protocol/icd/icd_loader.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/aruco.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <thread>

namespace sta {

using bench::load_average;
using bench::thread_cpu_ms;

namespace {

// The goal (issue 11): detection to result under 30 ms for a 2448x2048 frame. As a
// ratio: 30 ms over the reference's one-thread CPU time on the development machine (Intel
// Xeon with AVX-512, 146-157 ms on the seed-200 far / intermediate / close captures at load
// 10-12, where our one-thread CPU time was 63 ms: ratio 0.40-0.43). The ratio of the same
// run follows a regression on any CPU and load; the milliseconds alone move with both.
// The OS container's goal (issue 13): detection to pose under 120 ms on one thread for a
// 2448x2048 frame; as a ratio by the same reckoning, 120 ms over the reference's 150 ms.
// The tag boards' (issue 14): detection to pose under 30 ms, the Bit Carousel's ratio.
struct Goal {
  double ms, ratio;
};
Goal goal_for(const std::string& target) { return target == "os_container" ? Goal{120.0, 0.80} : Goal{30.0, 0.20}; }

using bench::median;
using bench::ms_since;
using Clock = std::chrono::steady_clock;

// The reference: the detector's image stage as plain OpenCV calls on the whole frame, one
// thread - log radiance, two box filters, two compares, two labellings with statistics, a
// Gaussian blur and a Laplacian - with fixed sizes, so that its work is the same for every
// capture and its time follows the CPU (and OpenCV's own AVX2 dispatch) and the load that
// our figure sees. Medians of `repeats`: wall ms and the calling thread's CPU ms.
struct Reference {
  double wall = 0, cpu = 0;
};
Reference reference_ms(const cv::Mat& radiance, int repeats) {
  std::vector<double> t, c;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = Clock::now();
    const double c0 = thread_cpu_ms();
    cv::Mat logi, near, wide, labels, stats, centroids, smooth, lap;
    cv::add(radiance, cv::Scalar(1e-3 * std::max(1e-12, cv::mean(radiance)[0])), logi);
    cv::log(logi, logi);
    cv::boxFilter(logi, near, CV_32F, cv::Size(31, 31), cv::Point(-1, -1), true, cv::BORDER_REPLICATE);
    cv::boxFilter(logi, wide, CV_32F, cv::Size(61, 61), cv::Point(-1, -1), true, cv::BORDER_REPLICATE);
    cv::connectedComponentsWithStats((logi - near) < -1.0, labels, stats, centroids, 8, CV_32S);
    cv::connectedComponentsWithStats((logi - wide) > 0.7, labels, stats, centroids, 8, CV_32S);
    cv::GaussianBlur(radiance, smooth, cv::Size(0, 0), 4.0, 4.0, cv::BORDER_REPLICATE);
    cv::Laplacian(smooth, lap, CV_32F, 3);
    t.push_back(ms_since(t0));
    c.push_back(thread_cpu_ms() - c0);
  }
  return {median(t), median(c)};
}

struct Timing {
  double detect = 0, match = 0, pose = 0, glove = 0, total = 0, cpu = 0;
  std::string status;
};

Timing time_localize(const Capture& c, const PreprocessedCapture& pre, const Icd& icd, const LocalizeOptions& opt,
                     int threads, int repeats) {
  cv::setNumThreads(threads);
  std::vector<double> det, match, pose, glove, total, cpu;
  Timing t;
  const auto view = os_view_context(c, icd);
  for (int r = 0; r < repeats; ++r) {
    const double c0 = thread_cpu_ms();
    double d = 0, m = 0, p = 0, g = 0;
    if (c.manifest.target == "os_container") {
      const auto L = os_container::localize(pre.image.tonemapped, pre.image.radiance, pre.invalid, c.camera, icd.os_container,
                                            *c.manifest.prior_T_cam_target, view, opt.os_container);
      d = L.detect_ms, m = L.match_ms, p = L.pose_ms;
      t.status = L.status;
    } else if (is_tag_board(c.manifest.target)) {
      // The same call localize_capture makes; "match" is the corner refinement here.
      const auto L = tag_board::localize(pre.image.tonemapped, pre.image.radiance, pre.invalid, c.camera,
                                         tag_board_model(icd, c.manifest.target), *c.manifest.prior_T_cam_target, opt.tag_board);
      d = L.detect_ms, m = L.refine_ms, p = L.pose_ms;
      t.status = L.status;
    } else {
      const auto L = bit_carousel::localize(pre.image.radiance, pre.invalid, c.camera, icd.bit_carousel,
                                            *c.manifest.prior_T_cam_target, opt.bit_carousel);
      d = L.detect_ms, m = L.match_ms, p = L.pose_ms, g = L.glove_ms;
      t.status = L.status;
    }
    cpu.push_back(thread_cpu_ms() - c0);
    det.push_back(d);
    match.push_back(m);
    pose.push_back(p);
    glove.push_back(g);
    total.push_back(d + m + p + g);
  }
  t.detect = median(det);
  t.match = median(match);
  t.pose = median(pose);
  t.glove = median(glove);
  t.total = median(total);
  t.cpu = median(cpu);
  cv::setNumThreads(1);
  return t;
}

nlohmann::json to_json(const Timing& t, int threads, const Reference& ref, const Goal& goal) {
  nlohmann::json j = {{"threads", threads}, {"detect_ms", t.detect}, {"match_ms", t.match}, {"pose_ms", t.pose},
                      {"glove_ms", t.glove}, {"detection_to_result_ms", t.total}, {"cpu_ms", t.cpu},
                      {"over_target", t.total / goal.ms}, {"over_reference", t.total / ref.wall}, {"status", t.status}};
  // One thread: the calling thread's CPU time is the whole work, and it counts no other
  // process's turns on the cores, so this ratio is the steadier one on a loaded machine.
  if (threads == 1) j["cpu_over_reference_cpu"] = t.cpu / ref.cpu;
  return j;
}

// Corner error against the truth of one detector on one frame: per corner the distance to
// the truth's projection of the same tag's corner (ours: in tag_corners_target's order, as
// the detections promise; ArUco: the nearest of the four, FIELD-NOTES: its order differs).
struct CornerError {
  int tags = 0, corners = 0;
  double sq = 0, max = 0;
  void add(double e) {
    sq += e * e;
    max = std::max(max, e);
    ++corners;
  }
  [[nodiscard]] double rms() const { return corners ? std::sqrt(sq / corners) : NAN; }
};

struct TagComparison {
  double ours_ms = 0;  // the caller's median detection-to-pose time of the same frame, one thread
  double aruco_ms = 0, aruco_cpu_ms = 0;
  int ours_tags = 0, aruco_tags = 0, aruco_other_ids = 0, layout_tags = 0;
  CornerError ours, aruco;
  bool has_truth = false;
};

// OpenCV's ArUco detector on the tonemapped frame, one thread, medians of `repeats`; and both
// detectors' corners against the truth when the capture holds one. Ours are the corners of
// the tags the localization used.
TagComparison compare_with_aruco(const Capture& c, const PreprocessedCapture& pre, const Icd& icd, const LocalizeOptions& opt,
                                 int repeats) {
  cv::setNumThreads(1);
  const TagBoardModel& model = tag_board_model(icd, c.manifest.target);
  TagComparison cmp;
  cmp.layout_tags = static_cast<int>(model.tags.size());
  cv::Mat gray;
  if (pre.image.tonemapped.depth() == CV_8U) gray = pre.image.tonemapped;
  else pre.image.tonemapped.convertTo(gray, CV_8U, 255.0);
  const auto dict = cv::aruco::getPredefinedDictionary(cv::aruco::DICT_APRILTAG_36h11);
  const auto params = cv::aruco::DetectorParameters::create();
  params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_SUBPIX;
  std::vector<std::vector<cv::Point2f>> corners;
  std::vector<int> ids;
  std::vector<double> wall, cpu;
  for (int r = 0; r < repeats; ++r) {
    corners.clear();
    ids.clear();
    const auto t0 = Clock::now();
    const double c0 = thread_cpu_ms();
    cv::aruco::detectMarkers(gray, dict, corners, ids, params);
    wall.push_back(ms_since(t0));
    cpu.push_back(thread_cpu_ms() - c0);
  }
  cmp.aruco_ms = median(wall);
  cmp.aruco_cpu_ms = median(cpu);
  const auto L = tag_board::localize(pre.image.tonemapped, pre.image.radiance, pre.invalid, c.camera, model,
                                     *c.manifest.prior_T_cam_target, opt.tag_board);
  cmp.ours_tags = static_cast<int>(L.used_tags.size());
  auto layout_tag = [&](int id) -> const TagMarker* {
    const auto it = std::find_if(model.tags.begin(), model.tags.end(), [&](const TagMarker& t) { return t.id == id; });
    return it == model.tags.end() ? nullptr : &*it;
  };
  for (int id : ids) {
    if (layout_tag(id)) ++cmp.aruco_tags;
    else ++cmp.aruco_other_ids;
  }
  if (!c.manifest.truth.contains("T_cam_target")) return cmp;
  cmp.has_truth = true;
  const Pose truth = pose_from_json(c.manifest.truth["T_cam_target"], "truth.T_cam_target");
  for (const auto& d : L.detections) {
    if (d.tag_index < 0 || !d.rejected.empty() || static_cast<size_t>(d.tag_index) >= model.tags.size()) continue;
    const auto q = tag_corners_image(c.camera, model.tags[static_cast<size_t>(d.tag_index)], truth);
    if (!q) continue;
    ++cmp.ours.tags;
    for (size_t k = 0; k < 4; ++k) cmp.ours.add((d.corners_px[k] - (*q)[k]).norm());
  }
  for (size_t i = 0; i < ids.size(); ++i) {
    const TagMarker* tag = layout_tag(ids[i]);
    const auto q = tag ? tag_corners_image(c.camera, *tag, truth) : std::nullopt;
    if (!q || corners[i].size() != 4) continue;
    ++cmp.aruco.tags;
    for (const cv::Point2f& p : corners[i]) {
      double best = INFINITY;
      for (const auto& t : *q) best = std::min(best, (Eigen::Vector2d(p.x, p.y) - t).norm());
      cmp.aruco.add(best);
    }
  }
  return cmp;
}

nlohmann::json to_json(const TagComparison& t) {
  auto err = [&](const CornerError& e) {
    return nlohmann::json{{"tags", e.tags}, {"corners", e.corners}, {"rms_px", t.has_truth ? nlohmann::json(e.rms()) : nullptr},
                          {"max_px", t.has_truth ? nlohmann::json(e.max) : nullptr}};
  };
  return {{"ours_detection_to_pose_ms", t.ours_ms}, {"aruco_detect_ms", t.aruco_ms}, {"aruco_detect_cpu_ms", t.aruco_cpu_ms},
          {"ours_over_aruco", t.ours_ms / t.aruco_ms}, {"layout_tags", t.layout_tags}, {"ours_tags_used", t.ours_tags},
          {"aruco_layout_tags", t.aruco_tags}, {"aruco_other_ids", t.aruco_other_ids}, {"ours_corner_error", err(t.ours)},
          {"aruco_corner_error", err(t.aruco)},
          {"aruco_settings", "DICT_APRILTAG_36h11, DetectorParameters defaults, CORNER_REFINE_SUBPIX, one thread"}};
}

}  // namespace

int bench_localize_tool_main(int argc, char** argv) {
  CLI::App app{"Bit Carousel, OS container or tag-board (os_lid, workbench) detection-to-result time at one thread and all "
               "threads (preprocessing excluded), per stage, as ratios to the goal (30 ms; OS 120 ms) and to an OpenCV reference "
               "on the same frame; on tag boards also OpenCV's ArUco detector on the same frames (speed, corner error against "
               "the truth)"};
  std::vector<std::string> dirs;
  int repeats = 5;
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  bool json = false, check = false;
  double margin = 0.2;
  app.add_option("CAPTURE_DIR", dirs, "bit_carousel, os_container, os_lid or workbench capture folders (e.g. from sta-sim capture)")
      ->required();
  app.add_option("--repeat", repeats, "localizations per capture (the median is reported)")->check(CLI::PositiveNumber);
  app.add_option("--threads", threads, "threads of the second measurement (OpenCV's pool; the first is one thread)")
      ->check(CLI::Range(1, 256));
  app.add_flag("--json", json, "print one JSON object");
  app.add_flag("--check", check,
               "exit 1 when a one-thread time over the reference exceeds its target ratio by more than --margin");
  app.add_option("--margin", margin, "allowed excess over a ratio target for --check (0.2 = 20 %)")->check(CLI::Range(0.0, 2.0));
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  cv::setNumThreads(1);
  const Icd icd = load_icd(default_icd_dir());
  const LocalizeOptions opt = localize_options_from_icd(icd);
  const bench::CpuInfo cpu = bench::cpu_info();
  nlohmann::json j;
  j["benchmark"] = "bench-localize";
  j["cpu"] = bench::to_json(cpu);
  j["targets"] = {{"bit_carousel", {{"detection_to_result_ms", goal_for("bit_carousel").ms}, {"over_reference_max", goal_for("bit_carousel").ratio}}},
                  {"os_container", {{"detection_to_result_ms", goal_for("os_container").ms}, {"over_reference_max", goal_for("os_container").ratio}}},
                  {"tag_board", {{"detection_to_result_ms", goal_for("os_lid").ms}, {"over_reference_max", goal_for("os_lid").ratio}}},
                  {"check_margin", margin}};
  j["repeat"] = repeats;
  j["captures"] = nlohmann::json::array();
  if (!json) {
    fmt::print("Wall times are medians of {} runs; CPU is the calling thread's CPU time for the whole localization.\n", repeats);
    fmt::print("{}", bench::describe(cpu));
    fmt::print("Reference: log, 2 box filters, 2 compares + connectedComponentsWithStats, GaussianBlur + Laplacian of the "
               "whole radiance frame in OpenCV, one thread.\n");
    fmt::print("Stages: detect; match (Bit Carousel: ring model + assignment; OS: model fit + assignment; tag boards: corner "
               "refinement on the radiance); pose; glove (Bit Carousel only).\n");
    fmt::print("| capture | target | frame | preprocess ms | threads | detect ms | match ms | pose ms | glove ms | "
               "detection-to-result ms | CPU ms | goal ms | / goal | reference ms (CPU) | / reference | CPU / reference CPU | target "
               "ratio | status |\n");
    fmt::print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  }
  int worst_rc = 0;
  bool check_ok = true;
  std::vector<std::string> tag_rows;  // the ArUco comparison, printed after the timing table
  for (const auto& d : dirs) {
    Capture c;
    PreprocessedCapture pre;
    try {
      c = read_capture(d);
      if (c.manifest.target != "bit_carousel" && c.manifest.target != "os_container" && !is_tag_board(c.manifest.target))
        throw CaptureError(d + ": target: bench-localize takes bit_carousel, os_container, os_lid or workbench captures, not " +
                           c.manifest.target);
      pre = preprocess_capture(c);
    } catch (const CaptureError& e) {
      std::fprintf(stderr, "sta-bench-localize: %s\n", e.what());
      return 2;
    }
    const Reference ref = reference_ms(pre.image.radiance, std::min(repeats, 3));
    const Timing one = time_localize(c, pre, icd, opt, 1, repeats);
    std::optional<Timing> all;
    if (threads > 1) all = time_localize(c, pre, icd, opt, threads, repeats);
    const Goal goal = goal_for(c.manifest.target);
    const bool ok = one.cpu / ref.cpu <= goal.ratio * (1.0 + margin);
    check_ok = check_ok && ok;
    nlohmann::json cj = {{"capture", d}, {"target", c.manifest.target}, {"width", c.camera.width}, {"height", c.camera.height},
                         {"preprocess_ms", pre.preprocess_ms}, {"reference_ms", ref.wall}, {"reference_cpu_ms", ref.cpu},
                         {"one_thread", to_json(one, 1, ref, goal)}};
    if (all) cj["all_threads"] = to_json(*all, threads, ref, goal);
    if (is_tag_board(c.manifest.target)) {
      TagComparison cmp = compare_with_aruco(c, pre, icd, opt, repeats);
      cmp.ours_ms = one.total;
      cj["aruco_comparison"] = to_json(cmp);
      auto err = [&](const CornerError& e) {
        return cmp.has_truth ? fmt::format("{} | {:.4f} / {:.4f}", e.tags, e.rms(), e.max) : fmt::format("{} | - (no truth)", e.tags);
      };
      tag_rows.push_back(fmt::format("| {} | {} | {:.1f} | {:.1f} ({:.1f}) | {:.2f} | {} / {} | {} | {} | {} |", d, c.manifest.target,
                                     cmp.ours_ms, cmp.aruco_ms, cmp.aruco_cpu_ms, cmp.ours_ms / cmp.aruco_ms, cmp.ours_tags,
                                     cmp.layout_tags, cmp.aruco_other_ids, err(cmp.ours), err(cmp.aruco)));
    }
    j["captures"].push_back(cj);
    if (!json) {
      auto row = [&](const Timing& t, int n) {
        const std::string cpu_ratio = n == 1 ? fmt::format("{:.3f}", t.cpu / ref.cpu) : "-";
        fmt::print("| {} | {} | {}x{} | {:.1f} | {} | {:.1f} | {:.2f} | {:.2f} | {:.2f} | {:.1f} | {:.1f} | {:.0f} | {:.2f} | {:.1f} ({:.1f}) | {:.3f} | {} | {:.2f} | {} |\n",
                   d, c.manifest.target, c.camera.width, c.camera.height, pre.preprocess_ms, n, t.detect, t.match, t.pose, t.glove,
                   t.total, t.cpu, goal.ms, t.total / goal.ms, ref.wall, ref.cpu, t.total / ref.wall, cpu_ratio, goal.ratio, t.status);
      };
      row(one, 1);
      if (all) row(*all, threads);
    }
    if (one.status != "ok" || (all && all->status != "ok")) worst_rc = 1;
  }
  j["load_average"] = load_average();
  if (check) j["check"] = check_ok ? "pass" : "fail";
  if (!json && !tag_rows.empty()) {
    fmt::print("\nTag boards against OpenCV's ArUco detector on the same tonemapped frames, one thread (cv::aruco::detectMarkers, "
               "DICT_APRILTAG_36h11, default parameters, CORNER_REFINE_SUBPIX). Ours: detection to pose (median of the runs "
               "above); ArUco: detection with its corner refinement only, no pose. Corner error: distance to the truth's "
               "projection of the layout tag's corner (ours in tag_corners_target's order; ArUco's matched by position, its "
               "order differs), over the tags each used (ours) or found with a layout id (ArUco).\n");
    fmt::print("| capture | target | ours ms | ArUco ms (CPU) | ours / ArUco | ours tags used / layout | ArUco ids not in the "
               "layout | ours tags compared | ours corner error RMS / max [px] | ArUco layout tags | ArUco corner error RMS / max "
               "[px] |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (const auto& r : tag_rows) fmt::print("{}\n", r);
  }
  if (json) {
    fmt::print("{}\n", j.dump());
  } else {
    fmt::print("goal: detection to result < {:.0f} ms (Bit Carousel, tag boards), < {:.0f} ms (OS container) on one thread for a "
               "2448x2048 frame; load average {}\n", goal_for("bit_carousel").ms, goal_for("os_container").ms, load_average());
    if (check)
      fmt::print("check: {} (one-thread CPU / reference CPU <= the target's ratio plus the {:.0f} % margin on every capture)\n",
                 check_ok ? "pass" : "FAIL", 100 * margin);
  }
  if (worst_rc) return worst_rc;
  return check && !check_ok ? 1 : 0;
}

}  // namespace sta
