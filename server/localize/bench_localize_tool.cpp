// sta bench-localize CAPTURE_DIR...: Bit Carousel detection-to-result time (detect, match,
// pose, glove; preprocessing excluded) at one thread and at all threads, as ratios to the
// 30 ms goal and to a reference measured on the same frame in the same run: OpenCV's own
// ellipse detector (ximgproc EdgeDrawing), one thread. The ratio to the reference follows a
// regression on any CPU; the milliseconds alone also move with the CPU and the load.
#include "server/localize/localize_capture.hpp"
#include "server/bench/bench_clock.hpp"
#include "server/bench/cpu_info.hpp"
#include "server/tools.hpp"

#include "protocol/icd/icd_loader.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/ximgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <thread>

namespace sta {

using bench::load_average;
using bench::thread_cpu_ms;

namespace {

// The goal (issue 11): detection to result under 30 ms for a 2448x2048 frame. As a
// ratio to the reference: 30 ms over the reference's 1-thread time on the far / intermediate /
// close captures of seed 200 measured on the development machine (Intel Xeon, SSE2..AVX-512,
// see docs/bit-carousel.md). The reference detects ellipses in the whole frame, so the ratio
// scales with the CPU as both codes do.
constexpr double kTargetMs = 30.0;
constexpr double kTargetRatio = 0.25;

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// OpenCV's ellipse detector on the tonemapped 8-bit frame (a copy: with Sigma < 1 it blurs
// its input in place, contrib #4203), median wall ms of `repeats` (at most 3).
double reference_ms(const cv::Mat& tonemapped, int repeats) {
  cv::Mat eight;
  if (tonemapped.depth() == CV_8U) eight = tonemapped;
  else tonemapped.convertTo(eight, CV_8U, 255.0);
  std::vector<double> t;
  for (int r = 0; r < repeats; ++r) {
    cv::Mat in = eight.clone();
    const auto t0 = Clock::now();
    auto ed = cv::ximgproc::createEdgeDrawing();
    ed->detectEdges(in);
    std::vector<cv::Vec6d> ellipses;
    ed->detectEllipses(ellipses);
    t.push_back(ms_since(t0));
  }
  return median(t);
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
  for (int r = 0; r < repeats; ++r) {
    const double c0 = thread_cpu_ms();
    const auto L = bit_carousel::localize(pre.image.radiance, pre.invalid, c.camera, icd.bit_carousel,
                                          *c.manifest.prior_T_cam_target, opt.bit_carousel);
    det.push_back(L.detect_ms);
    match.push_back(L.match_ms);
    pose.push_back(L.pose_ms);
    glove.push_back(L.glove_ms);
    total.push_back(L.detect_ms + L.match_ms + L.pose_ms + L.glove_ms);
    cpu.push_back(thread_cpu_ms() - c0);
    t.status = L.status;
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

nlohmann::json to_json(const Timing& t, int threads, double ref) {
  return {{"threads", threads}, {"detect_ms", t.detect}, {"match_ms", t.match}, {"pose_ms", t.pose},
          {"glove_ms", t.glove}, {"detection_to_result_ms", t.total}, {"cpu_ms", t.cpu},
          {"over_target", t.total / kTargetMs}, {"over_reference", t.total / ref}, {"status", t.status}};
}

}  // namespace

int bench_localize_tool_main(int argc, char** argv) {
  CLI::App app{"Bit Carousel detection-to-result time at one thread and all threads (preprocessing excluded), as ratios "
               "to the 30 ms goal and to OpenCV's ellipse detector on the same frame"};
  std::vector<std::string> dirs;
  int repeats = 5;
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  bool json = false, check = false;
  double margin = 0.2;
  app.add_option("CAPTURE_DIR", dirs, "bit_carousel capture folders (e.g. from sta-sim capture)")->required();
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
  j["targets"] = {{"detection_to_result_ms", kTargetMs}, {"over_reference_max", kTargetRatio}, {"check_margin", margin}};
  j["repeat"] = repeats;
  j["captures"] = nlohmann::json::array();
  if (!json) {
    fmt::print("Wall times are medians of {} runs; CPU is the calling thread's CPU time for the whole localization.\n", repeats);
    fmt::print("{}", bench::describe(cpu));
    fmt::print("Reference: OpenCV ximgproc EdgeDrawing detectEdges + detectEllipses on the same tonemapped frame, one thread.\n");
    fmt::print("| capture | frame | preprocess ms | threads | detect ms | match ms | pose ms | glove ms | detection-to-result ms | "
               "CPU ms | / {:.0f} ms target | reference ms | / reference (target <= {:.2f}) | status |\n",
               kTargetMs, kTargetRatio);
    fmt::print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  }
  int worst_rc = 0;
  bool check_ok = true;
  for (const auto& d : dirs) {
    Capture c;
    PreprocessedCapture pre;
    try {
      c = read_capture(d);
      if (c.manifest.target != "bit_carousel") throw CaptureError(d + ": target: bench-localize takes bit_carousel captures");
      pre = preprocess_capture(c);
    } catch (const CaptureError& e) {
      std::fprintf(stderr, "sta-bench-localize: %s\n", e.what());
      return 2;
    }
    const double ref = reference_ms(pre.image.tonemapped, std::min(repeats, 3));  // it takes 5-10x our time
    const Timing one = time_localize(c, pre, icd, opt, 1, repeats);
    std::optional<Timing> all;
    if (threads > 1) all = time_localize(c, pre, icd, opt, threads, repeats);
    const bool ok = one.total / ref <= kTargetRatio * (1.0 + margin);
    check_ok = check_ok && ok;
    nlohmann::json cj = {{"capture", d}, {"width", c.camera.width}, {"height", c.camera.height},
                         {"preprocess_ms", pre.preprocess_ms}, {"reference_ms", ref}, {"one_thread", to_json(one, 1, ref)}};
    if (all) cj["all_threads"] = to_json(*all, threads, ref);
    j["captures"].push_back(cj);
    if (!json) {
      auto row = [&](const Timing& t, int n) {
        fmt::print("| {} | {}x{} | {:.1f} | {} | {:.1f} | {:.2f} | {:.2f} | {:.2f} | {:.1f} | {:.1f} | {:.2f} | {:.1f} | {:.3f} | {} |\n", d,
                   c.camera.width, c.camera.height, pre.preprocess_ms, n, t.detect, t.match, t.pose, t.glove, t.total, t.cpu,
                   t.total / kTargetMs, ref, t.total / ref, t.status);
      };
      row(one, 1);
      if (all) row(*all, threads);
    }
    if (one.status != "ok" || (all && all->status != "ok")) worst_rc = 1;
  }
  j["load_average"] = load_average();
  if (check) j["check"] = check_ok ? "pass" : "fail";
  if (json) {
    fmt::print("{}\n", j.dump());
  } else {
    fmt::print("goal: detection to result < {:.0f} ms for a 2448x2048 frame; load average {}\n", kTargetMs, load_average());
    if (check)
      fmt::print("check: {} (one-thread time / reference <= {:.2f} plus the {:.0f} % margin = {:.3f} on every capture)\n",
                 check_ok ? "pass" : "FAIL", kTargetRatio, 100 * margin, kTargetRatio * (1.0 + margin));
  }
  if (worst_rc) return worst_rc;
  return check && !check_ok ? 1 : 0;
}

}  // namespace sta
