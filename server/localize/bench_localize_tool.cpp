// sta bench-localize CAPTURE_DIR...: detection-to-pose time on one thread for full frames,
// printed beside the preprocessing time of the same frames (the reference of the run).
#include "server/localize/localize_capture.hpp"
#include "server/bench/bench_clock.hpp"
#include "server/tools.hpp"

#include "protocol/icd/icd_loader.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <opencv2/core.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>

namespace sta {

using bench::load_average;
using bench::thread_cpu_ms;

int bench_localize_tool_main(int argc, char** argv) {
  CLI::App app{"Bit Carousel detection-to-pose time on one thread (excluding preprocessing), with the preprocessing time"};
  std::vector<std::string> dirs;
  int repeats = 5;
  app.add_option("CAPTURE_DIR", dirs, "bit_carousel capture folders (e.g. from sta-sim capture)")->required();
  app.add_option("--repeat", repeats, "localizations per capture (the median is reported)")->check(CLI::PositiveNumber);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  cv::setNumThreads(1);
  const Icd icd = load_icd(default_icd_dir());
  const LocalizeOptions opt = localize_options_from_icd(icd);
  fmt::print("Wall times are medians of {} runs; CPU is this thread's CPU time for the whole localization.\n", repeats);
  fmt::print("| capture | frame | preprocess ms | detect ms | match ms | pose ms | glove ms | detection-to-result ms | CPU ms | status |\n");
  fmt::print("|---|---|---|---|---|---|---|---|---|---|\n");
  int worst_rc = 0;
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
    std::vector<double> det, match, pose, glove, total, cpu;
    std::string status;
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
      status = L.status;
    }
    auto med = [](std::vector<double> v) {
      std::sort(v.begin(), v.end());
      return v[v.size() / 2];
    };
    fmt::print("| {} | {}x{} | {:.1f} | {:.1f} | {:.2f} | {:.2f} | {:.2f} | {:.1f} | {:.1f} | {} |\n", d, c.camera.width,
               c.camera.height, pre.preprocess_ms, med(det), med(match), med(pose), med(glove), med(total), med(cpu), status);
    if (status != "ok") worst_rc = 1;
  }
  fmt::print("budget: detection to pose < 80 ms on one thread for a 2448x2048 frame; load average {}\n", load_average());
  return worst_rc;
}

}  // namespace sta
