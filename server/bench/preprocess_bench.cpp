// Benchmark of the preprocessing on a full-size synthetic bracket, at one thread and at all
// threads, against the OpenCV photo module doing the same work in the same run at the same thread counts.
// Prints figures as ratios to the reference and to the targets; not a test.
#include "server/bench/preprocess_bench.hpp"
#include "server/bench/bench_clock.hpp"
#include "server/bench/cpu_info.hpp"

#include "algorithms/preprocess/preprocessor.hpp"
#include "protocol/icd/icd_loader.hpp"

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/photo.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <malloc.h>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace sta {

namespace {

using bench::median;
using bench::ms_since;
using bench::thread_cpu_ms;
using Clock = std::chrono::steady_clock;

// kB from /proc/self/status ("VmRSS" or "VmHWM").
double proc_status_kb(const std::string& key) {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind(key + ":", 0) == 0) return std::stod(line.substr(key.size() + 1));
  return 0.0;
}
// Resets the peak-RSS counter (VmHWM) to the current RSS (Linux >= 4.0).
bool reset_peak_rss() {
  std::ofstream f("/proc/self/clear_refs");
  f << "5";
  return static_cast<bool>(f);
}

// A sunlit face with a shadow across it, bolts (bright heads, dark sockets), gradients and a
// few specular glints: about 5 decades of radiance (e-/s at the optical centre).
cv::Mat synth_scene(const CameraModel& cam) {
  const double sun = cam.sun_albedo1_e_per_s;
  cv::Mat r(cam.height, cam.width, CV_32F);
  for (int y = 0; y < cam.height; ++y) {
    auto* row = r.ptr<float>(y);
    for (int x = 0; x < cam.width; ++x) {
      const bool shadow = x + 0.4 * y > 0.75 * cam.width;  // the arm's shadow
      const double albedo = 0.25 + 0.1 * std::sin(x * 0.01) * std::cos(y * 0.013);
      row[x] = static_cast<float>(albedo * sun * (shadow ? cam.sky_fraction : 1.0));
    }
  }
  cv::RNG rng(5);
  for (int i = 0; i < 48; ++i) {
    const cv::Point c(rng.uniform(60, cam.width - 60), rng.uniform(60, cam.height - 60));
    const float scale = r.at<float>(c) / 0.25f;
    cv::circle(r, c, 40, cv::Scalar(0.6 * scale), cv::FILLED, cv::LINE_AA);
    cv::circle(r, c, 18, cv::Scalar(0.04 * scale), cv::FILLED, cv::LINE_AA);
  }
  for (int i = 0; i < 20; ++i)
    cv::circle(r, cv::Point(rng.uniform(0, cam.width), rng.uniform(0, cam.height)), 3, cv::Scalar(300 * sun), cv::FILLED);
  return r;
}

// The ICD sensor model in bulk (Gaussian shot noise; fine for timing input).
cv::Mat synth_frame(const cv::Mat& radiance, const cv::Mat& response, const CameraModel& cam, double t_us, int seed) {
  cv::Mat mu = radiance.mul(response) * (t_us * 1e-6) + cam.dark_current_e_per_s * t_us * 1e-6;
  cv::Mat n(mu.size(), CV_32F);
  cv::theRNG().state = static_cast<uint64_t>(seed) * 7919u + 1u;
  cv::randn(n, 0.0, 1.0);
  cv::Mat sd;
  cv::sqrt(cv::max(mu, 0.0), sd);
  cv::Mat e = mu + sd.mul(n);
  e = cv::min(e, cam.full_well_e);
  cv::randn(n, 0.0, cam.read_noise_e);
  e += n;
  cv::Mat dn;
  e.convertTo(dn, CV_16U, 1.0 / cam.gain_e_per_dn, cam.black_level_dn);
  return cv::min(dn, cam.max_dn());
}

// The goals for this benchmark (issue 11): the whole preprocessing of the bracket
// under 25 ms and at least 100 times faster than the OpenCV reference of the same run.
constexpr double kTargetTotalMs = 25.0;
constexpr double kTargetSpeedup = 100.0;

struct StageTimes {
  int threads = 1;
  double merge = 0, tonemap = 0, undistort = 0, total = 0;            // wall ms, medians
  double merge_cpu = 0, tonemap_cpu = 0, undistort_cpu = 0, total_cpu = 0;  // this thread's CPU ms
  preprocess::MergeStats stats;
};

// Median wall and calling-thread CPU times of `repeat` runs of the three stages with
// OpenCV's pool at `threads` (the stages split their rows over it).
StageTimes time_stages(int threads, int repeat, const std::vector<cv::Mat>& frames, const std::vector<double>& exposures,
                       const preprocess::FlatField& flat, preprocess::HdrMerger& merger,
                       preprocess::Tonemapper& tonemapper, const preprocess::Undistorter& undistorter, cv::Mat& radiance,
                       cv::Mat& flags, cv::Mat& tonemapped, cv::Mat& undistorted) {
  cv::setNumThreads(threads);
  preprocess::LogRadiance log;
  log.block = preprocess::TonemapOptions{}.base_block_px;
  std::vector<double> merge_ms, tonemap_ms, undistort_ms, total_ms, merge_cpu, tonemap_cpu, undistort_cpu, total_cpu;
  StageTimes st;
  st.threads = threads;
  for (int r = 0; r < repeat; ++r) {
    const double cpu0 = thread_cpu_ms();
    const auto start = Clock::now();
    // The merge pass also makes the tonemap's log radiance and block means, as
    // Preprocessor::run does: the tonemap stage then starts from them.
    st.stats = merger.merge(frames, exposures, &flat, radiance, flags, &log);
    merge_ms.push_back(ms_since(start));
    double c = thread_cpu_ms();
    merge_cpu.push_back(c - cpu0);
    auto t = Clock::now();
    tonemapper.apply_log(log, tonemapped, CV_8U);
    tonemap_ms.push_back(ms_since(t));
    tonemap_cpu.push_back(thread_cpu_ms() - c);
    c = thread_cpu_ms();
    t = Clock::now();
    undistorter.apply(tonemapped, undistorted);
    undistort_ms.push_back(ms_since(t));
    undistort_cpu.push_back(thread_cpu_ms() - c);
    total_ms.push_back(ms_since(start));
    total_cpu.push_back(thread_cpu_ms() - cpu0);
  }
  st.merge = median(merge_ms);
  st.tonemap = median(tonemap_ms);
  st.undistort = median(undistort_ms);
  st.total = median(total_ms);
  st.merge_cpu = median(merge_cpu);
  st.tonemap_cpu = median(tonemap_cpu);
  st.undistort_cpu = median(undistort_cpu);
  st.total_cpu = median(total_cpu);
  return st;
}

nlohmann::json stages_json(const StageTimes& s) {
  return {{"threads", s.threads},
          {"total_ms", s.total},
          {"total_cpu_ms", s.total_cpu},
          {"stages_ms", {{"flat_field", 0.0},  // fused into the merge pass: one multiply per pixel
                         {"merge_with_flat_field", s.merge},
                         {"tonemap", s.tonemap},
                         {"undistort", s.undistort}}},
          {"stages_cpu_ms", {{"merge_with_flat_field", s.merge_cpu}, {"tonemap", s.tonemap_cpu}, {"undistort", s.undistort_cpu}}},
          {"merge_includes_tonemap_log", true},  // the log radiance and block means are made in the merge pass
          {"total_over_target", s.total / kTargetTotalMs}};
}

void print_stages(const StageTimes& s) {
  std::printf("  %d thread%s        wall ms   calling-thread CPU ms\n", s.threads, s.threads == 1 ? " " : "s");
  std::printf("  merge + flat + log  %8.1f   %8.1f\n", s.merge, s.merge_cpu);
  std::printf("  tonemap (8-bit)     %8.1f   %8.1f\n", s.tonemap, s.tonemap_cpu);
  std::printf("  undistort (remap)   %8.1f   %8.1f\n", s.undistort, s.undistort_cpu);
  std::printf("  total               %8.1f   %8.1f   = %.2f of the %.0f ms target\n", s.total, s.total_cpu,
              s.total / kTargetTotalMs, kTargetTotalMs);
}

// The OpenCV reference: MergeDebevec (8-bit input, linear response) + TonemapReinhard + remap
// with float maps, OpenCV's pool at `threads`. Wall ms per stage and the calling thread's CPU ms.
struct Reference {
  double convert_ms = 0, merge_ms = 0, tonemap_ms = 0, remap_ms = 0, cpu_ms = 0, peak_mb = 0;
  // The part of remap_ms / cpu_ms that builds the float maps: work ours does once per camera
  // and leaves out of its figures, so the ratios without it compare the same per-frame work.
  double table_ms = 0, table_cpu_ms = 0;
  [[nodiscard]] double total() const { return convert_ms + merge_ms + tonemap_ms + remap_ms; }
};

Reference run_reference(const std::vector<cv::Mat>& frames, const std::vector<double>& exposures, const CameraModel& cam,
                        int threads) {
  cv::setNumThreads(threads);
  Reference r;
  malloc_trim(0);
  const double baseline_kb = proc_status_kb("VmRSS");
  reset_peak_rss();
  const double cpu0 = thread_cpu_ms();
  auto t = Clock::now();
  std::vector<cv::Mat> eight;
  for (const auto& f : frames) {
    cv::Mat g, c;
    f.convertTo(g, CV_8U, 1.0 / 16.0);
    cv::cvtColor(g, c, cv::COLOR_GRAY2BGR);
    eight.push_back(c);
  }
  std::vector<float> times;
  for (double e : exposures) times.push_back(static_cast<float>(e * 1e-6));
  r.convert_ms = ms_since(t);
  t = Clock::now();
  cv::Mat hdr, ldr, out;
  cv::createMergeDebevec()->process(eight, hdr, times);
  r.merge_ms = ms_since(t);
  t = Clock::now();
  cv::createTonemapReinhard()->process(hdr, ldr);
  r.tonemap_ms = ms_since(t);
  t = Clock::now();
  const cv::Matx33d K(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  const cv::Vec<double, 5> dist(cam.k1, cam.k2, cam.p1, cam.p2, cam.k3);
  cv::Mat mx, my;
  const double table_cpu0 = thread_cpu_ms();
  cv::initUndistortRectifyMap(K, dist, cv::noArray(), K, ldr.size(), CV_32FC1, mx, my);
  r.table_cpu_ms = thread_cpu_ms() - table_cpu0;
  r.table_ms = ms_since(t);
  cv::remap(ldr, out, mx, my, cv::INTER_LINEAR);
  r.remap_ms = ms_since(t);
  r.cpu_ms = thread_cpu_ms() - cpu0;
  r.peak_mb = (proc_status_kb("VmHWM") - baseline_kb) / 1024.0;
  return r;
}

nlohmann::json reference_json(const Reference& r) {
  return {{"to_8bit_bgr", r.convert_ms}, {"merge_debevec", r.merge_ms}, {"tonemap_reinhard", r.tonemap_ms},
          {"remap", r.remap_ms}, {"remap_of_which_float_map_build", r.table_ms}};
}

}  // namespace

int preprocess_bench_main(int argc, char** argv) {
  CLI::App app{"sta-bench preprocess: time (one thread and all threads), peak memory and OpenCV ratio of the preprocessing",
               "sta-bench preprocess"};
  bool json = false, no_reference = false, check = false;
  int repeat = 5;
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  double margin = 0.2;
  std::string icd_dir = default_icd_dir().string();
  app.add_flag("--json", json, "print one JSON object");
  app.add_option("--repeat", repeat, "runs of our pipeline (median reported)")->check(CLI::Range(1, 100));
  app.add_option("--threads", threads,
                 "threads of the second measurement (OpenCV's pool; the first is always one thread)")
      ->check(CLI::Range(1, 256));
  app.add_flag("--no-reference", no_reference, "skip the (slow) OpenCV reference");
  app.add_flag("--check", check,
               "exit 1 when the one-thread speedup (thread CPU time) over the reference is below its target by more than --margin");
  app.add_option("--margin", margin, "allowed shortfall of a ratio target for --check (0.2 = 20 %)")
      ->check(CLI::Range(0.0, 0.9));
  app.add_option("--icd", icd_dir, "ICD folder (camera model)");
  CLI11_PARSE(app, argc, argv);
  if (check && no_reference) {
    std::fprintf(stderr, "sta-bench preprocess: --check needs the reference (drop --no-reference)\n");
    return 2;
  }

  cv::setNumThreads(1);
  const CameraModel cam = load_icd(icd_dir).camera;
  const std::vector<double> exposures{250.0, 1000.0, 4000.0, 16000.0};

  // Input: four 12-bit frames (counted in the baseline, they are the input).
  cv::Mat response(cam.height, cam.width, CV_32F);
  {
    cv::Mat prnu(response.size(), CV_32F);
    cv::theRNG().state = 99;
    cv::randn(prnu, 1.0, cam.prnu_rms);
    for (int y = 0; y < cam.height; ++y)
      for (int x = 0; x < cam.width; ++x)
        response.at<float>(y, x) = static_cast<float>(cam.vignetting_at(x, y)) * prnu.at<float>(y, x);
  }
  std::vector<cv::Mat> frames;
  {
    const cv::Mat scene = synth_scene(cam);
    for (size_t i = 0; i < exposures.size(); ++i)
      frames.push_back(synth_frame(scene, response, cam, exposures[i], static_cast<int>(i)));
  }
  response.release();

  // Give freed heap pages back first: glibc keeps the scene's and the response's freed
  // buffers resident, later allocations reuse them, and the peak then missed our buffers
  // (it read 1.1 MB).
  malloc_trim(0);
  const double baseline_kb = proc_status_kb("VmRSS");
  const bool peak_ok = reset_peak_rss();

  auto t0 = Clock::now();
  const preprocess::SensorModel sensor = preprocess::SensorModel::from_camera(cam);
  const preprocess::FlatField flat = preprocess::flat_field_from_vignetting(cam);
  const double flat_build_ms = ms_since(t0);
  t0 = Clock::now();
  const preprocess::Undistorter undistorter(cam);
  const double remap_build_ms = ms_since(t0);
  preprocess::HdrMerger merger(sensor);
  preprocess::Tonemapper tonemapper;
  cv::Mat radiance, flags, tonemapped, undistorted;
  const StageTimes one = time_stages(1, repeat, frames, exposures, flat, merger, tonemapper, undistorter, radiance, flags,
                                     tonemapped, undistorted);
  const double peak_kb = proc_status_kb("VmHWM");
  const double ours_peak_mb = (peak_kb - baseline_kb) / 1024.0;
  std::optional<StageTimes> all;
  if (threads > 1)
    all = time_stages(threads, repeat, frames, exposures, flat, merger, tonemapper, undistorter, radiance, flags,
                      tonemapped, undistorted);
  cv::setNumThreads(1);
  const preprocess::MergeStats& ms = one.stats;

  // The OpenCV reference at one thread, and again at the second measurement's thread count,
  // so that each of our figures is compared with the reference at the same thread count.
  Reference ref, ref_all;
  if (!no_reference) {
    radiance.release();
    flags.release();
    ref = run_reference(frames, exposures, cam, 1);
    if (all) ref_all = run_reference(frames, exposures, cam, threads);
    cv::setNumThreads(1);
  }
  const double ref_ms = ref.total();
  const double speedup = no_reference ? 0.0 : ref_ms / one.total;
  // --check judges the ratio of thread CPU times: at one thread it is the whole work of both,
  // and unlike the wall clock it counts no other process's turns on a shared machine.
  const double speedup_cpu = no_reference ? 0.0 : ref.cpu_ms / one.total_cpu;
  const double speedup_all = no_reference || !all ? 0.0 : ref_all.total() / all->total;
  const bool speedup_ok = speedup_cpu >= kTargetSpeedup * (1.0 - margin);
  const bench::CpuInfo cpu = bench::cpu_info();

  nlohmann::json j;
  j["benchmark"] = "preprocess";
  j["cpu"] = bench::to_json(cpu);
  j["load_average"] = bench::load_average();
  j["image"] = {{"width", cam.width}, {"height", cam.height}, {"frames", frames.size()}, {"bits", cam.bit_depth}};
  j["repeat"] = repeat;
  // The one-thread figures at the top level (as before), the all-thread ones under "all_threads".
  j.update(stages_json(one));
  if (all) j["all_threads"] = stages_json(*all);
  j["targets"] = {{"total_ms", kTargetTotalMs}, {"speedup_min", kTargetSpeedup}, {"check_margin", margin}};
  j["once_per_camera_ms"] = {{"flat_field_map", flat_build_ms}, {"remap_table", remap_build_ms}};
  j["peak_rss_mb"] = peak_ok ? ours_peak_mb : -1.0;
  j["flagged_saturated"] = ms.saturated_everywhere;
  j["flagged_dark"] = ms.dark_everywhere;
  if (!no_reference) {
    j["opencv_reference_threads"] = 1;
    j["opencv_reference_ms"] = ref_ms;
    j["opencv_reference_stages_ms"] = reference_json(ref);
    j["opencv_reference_peak_rss_mb"] = ref.peak_mb;
    j["opencv_reference_cpu_ms"] = ref.cpu_ms;
    j["speedup"] = speedup;
    j["speedup_cpu"] = speedup_cpu;
    j["speedup_over_target"] = speedup / kTargetSpeedup;
    j["speedup_cpu_over_target"] = speedup_cpu / kTargetSpeedup;
    j["opencv_reference_cpu_ms_without_map_build"] = ref.cpu_ms - ref.table_cpu_ms;
    j["speedup_cpu_without_reference_map_build"] = (ref.cpu_ms - ref.table_cpu_ms) / one.total_cpu;
    if (all) {
      j["all_threads"]["opencv_reference_ms"] = ref_all.total();
      j["all_threads"]["opencv_reference_stages_ms"] = reference_json(ref_all);
      j["all_threads"]["speedup"] = speedup_all;  // against the reference at the same thread count
      j["all_threads"]["speedup_vs_one_thread_reference"] = ref_ms / all->total;
    }
  } else {
    j["opencv_reference_ms"] = nullptr;
    j["speedup"] = nullptr;
  }
  if (check) j["check"] = speedup_ok ? "pass" : "fail";
  if (json) {
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("preprocess benchmark: %dx%d, %zu frames of %d bits, median of %d runs; load average %s\n", cam.width,
                cam.height, frames.size(), cam.bit_depth, repeat, bench::load_average().c_str());
    std::printf("%s", bench::describe(cpu).c_str());
    std::printf("  flat-field          fused into the merge (map built once per camera: %.1f ms)\n", flat_build_ms);
    std::printf("  undistort           remap table built once per camera: %.1f ms\n", remap_build_ms);
    print_stages(one);
    if (all) print_stages(*all);
    if (peak_ok)
      std::printf("  peak extra RSS      %8.1f MB   (one thread; target < 200 MB; input frames excluded)\n", ours_peak_mb);
    else
      std::printf("  peak extra RSS      unavailable (/proc/self/clear_refs not writable)\n");
    if (!no_reference) {
      std::printf("OpenCV reference (8-bit BGR + MergeDebevec + TonemapReinhard + remap), one thread: %.1f ms\n", ref_ms);
      std::printf("  to 8-bit BGR %.1f, MergeDebevec %.1f, TonemapReinhard %.1f, remap %.1f ms; peak extra RSS %.1f MB\n",
                  ref.convert_ms, ref.merge_ms, ref.tonemap_ms, ref.remap_ms, ref.peak_mb);
      std::printf("  one thread vs one thread: %.0fx the reference = %.2f of the target (>= %.0fx); by thread CPU time %.0fx = %.2f\n",
                  speedup, speedup / kTargetSpeedup, kTargetSpeedup, speedup_cpu, speedup_cpu / kTargetSpeedup);
      // Ours builds its remap table once per camera (reported above, not in the total); the
      // reference builds its float maps in every run. Without that build the reference does
      // the same per-frame work (still on 3 channels: MergeDebevec and TonemapReinhard take BGR).
      std::printf("  the reference's remap includes its float-map build, %.1f ms (%.1f ms CPU); without it, by thread CPU time %.0fx\n",
                  ref.table_ms, ref.table_cpu_ms, (ref.cpu_ms - ref.table_cpu_ms) / one.total_cpu);
      if (all) {
        std::printf("OpenCV reference at %d threads: %.1f ms (to 8-bit BGR %.1f, MergeDebevec %.1f, TonemapReinhard %.1f, remap %.1f)\n",
                    all->threads, ref_all.total(), ref_all.convert_ms, ref_all.merge_ms, ref_all.tonemap_ms, ref_all.remap_ms);
        std::printf("  %d threads vs %d threads: %.0fx the reference = %.2f of the target (against the one-thread reference: %.0fx)\n",
                    all->threads, all->threads, speedup_all, speedup_all / kTargetSpeedup, ref_ms / all->total);
      }
    }
    if (check)
      std::printf("check: %s (one-thread speedup by thread CPU time %.0fx, target %.0fx less the %.0f %% margin = %.0fx)\n",
                  speedup_ok ? "pass" : "FAIL", speedup_cpu, kTargetSpeedup, 100 * margin, kTargetSpeedup * (1.0 - margin));
  }
  return check && !speedup_ok ? 1 : 0;
}

}  // namespace sta
