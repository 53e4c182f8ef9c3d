#include "algorithms/preprocess/log_base.hpp"
#include "algorithms/preprocess/preprocessor.hpp"
#include "tests/algorithms/preprocess/synthetic_sensor.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

namespace sta::preprocess {
namespace {

// Square patches of uniform radiance, log-spaced from lo to hi (e-/s).
cv::Mat patch_scene(int w, int h, int patch, double lo, double hi, std::vector<std::pair<cv::Rect, double>>& patches) {
  cv::Mat r(h, w, CV_32F);
  const int cols = w / patch, rows = h / patch, n = cols * rows;
  for (int i = 0; i < n; ++i) {
    const cv::Rect rect((i % cols) * patch, (i / cols) * patch, patch, patch);
    const double v = lo * std::pow(hi / lo, static_cast<double>(i) / (n - 1));
    r(rect).setTo(v);
    patches.emplace_back(rect, v);
  }
  return r;
}

struct Bracket {
  std::vector<cv::Mat> frames;
  std::vector<double> exposures;
};

Bracket take(const test::SyntheticSensor& sensor, const cv::Mat& radiance, std::vector<double> exposures, uint64_t seed) {
  Bracket b;
  b.exposures = std::move(exposures);
  for (size_t i = 0; i < b.exposures.size(); ++i) b.frames.push_back(sensor.expose(radiance, b.exposures[i], seed + i));
  return b;
}

// Same size, type and bytes, row by row (a Mat's rows may be padded).
bool same(const cv::Mat& a, const cv::Mat& c) {
  if (a.size() != c.size() || a.type() != c.type()) return false;
  for (int y = 0; y < a.rows; ++y)
    if (std::memcmp(a.ptr(y), c.ptr(y), a.cols * a.elemSize()) != 0) return false;
  return true;
}

TEST(HdrMerge, PatchMeansWithinTwoPercentWhereSomeFrameExposedThemWell) {
  const CameraModel cam = test::small_camera(test::icd().camera, 320, 256);
  const test::SyntheticSensor sensor(cam);
  std::vector<std::pair<cv::Rect, double>> patches;
  // 80 levels over 5 decades: crosses every frame's saturation point many times.
  const cv::Mat truth = patch_scene(cam.width, cam.height, 32, 3e3, 3e8, patches);
  const Bracket b = take(sensor, truth, {2000.0, 30.0, 500.0, 125.0}, 11);  // any order

  Preprocessor pre(cam);
  PreprocessedImage out;
  pre.run(b.frames, b.exposures, out);

  const SensorModel sm = SensorModel::from_camera(cam);
  const double clip_e = (sm.clip_dn - sm.black_dn) * sm.gain_e_per_dn;
  int checked = 0;
  double worst = 0;
  for (const auto& [rect, value] : patches) {
    // "Exposed well": some frame collects 10..90 % of the clip signal at the patch's darkest corner.
    bool well = false;
    for (double t : b.exposures) {
      const double e = value * t * 1e-6;
      if (e > 0.1 * clip_e && e < 0.9 * 0.74 * clip_e) well = true;  // 0.74: corner vignetting
    }
    const double mean = cv::mean(out.radiance(rect))[0];
    if (!well) continue;
    ++checked;
    const double rel = mean / value - 1.0;
    worst = std::max(worst, std::abs(rel));
    // Regression guard: the worst patch measured 0.449 % (seeded noise, same every run); the
    // bound is 2.45x that, so a threefold loss fails.
    EXPECT_LT(std::abs(rel), 0.011) << "patch of " << value << " e-/s reads " << mean;
    EXPECT_EQ(cv::countNonZero(out.flags(rect)), 0) << "patch of " << value << " e-/s has flagged pixels";
  }
  EXPECT_GT(checked, 35);
  std::printf("[figure] merge: %d well-exposed patches over 5 decades, worst patch-mean error %.3f %%\n", checked,
              100 * worst);
}

TEST(HdrMerge, FlagsPixelsSaturatedOrDarkInEveryFrame) {
  const CameraModel cam = test::small_camera(test::icd().camera, 128, 96);
  const test::SyntheticSensor sensor(cam);
  cv::Mat truth(cam.height, cam.width, CV_32F, cv::Scalar(1e6));
  truth(cv::Rect(0, 0, 32, 32)).setTo(1e11);  // clips even at 10 us
  truth(cv::Rect(64, 0, 32, 32)).setTo(0.0);  // no light at all
  const Bracket b = take(sensor, truth, {10.0, 40.0, 160.0}, 3);
  Preprocessor pre(cam);
  PreprocessedImage out;
  pre.run(b.frames, b.exposures, out);
  const cv::Mat sat = out.flags(cv::Rect(0, 0, 32, 32)) == kPixelSaturated;
  const cv::Mat dark = out.flags(cv::Rect(64, 0, 32, 32)) == kPixelDark;
  EXPECT_EQ(cv::countNonZero(sat), 32 * 32);
  EXPECT_EQ(cv::countNonZero(dark), 32 * 32);
  EXPECT_EQ(out.merge.saturated_everywhere, 32 * 32);
  EXPECT_EQ(out.merge.dark_everywhere, 32 * 32);
  // The rest is measured, not flagged.
  EXPECT_EQ(cv::countNonZero(out.flags(cv::Rect(0, 48, 128, 48))), 0);
  // A saturated pixel carries the lower bound the shortest frame allows, not an invented value.
  const double bound = cv::mean(out.radiance(cv::Rect(8, 8, 16, 16)))[0];
  EXPECT_LT(bound, 1e11);
  EXPECT_GT(bound, 5e8);
}

TEST(HdrMerge, NoiseMatchesInverseVarianceCombination) {
  // A uniform patch seen well by two frames: the merged per-pixel scatter must beat the
  // better frame alone by the inverse-variance factor (after removing PRNU with a clean flat).
  const CameraModel cam = test::small_camera(test::icd().camera, 128, 128);
  const test::SyntheticSensor sensor(cam);
  const double value = 2e7;  // 1000 us: 20000 e (clips); 250 us: 5000 e; 62.5 us: 1250 e
  const cv::Mat truth(cam.height, cam.width, CV_32F, cv::Scalar(value));
  const cv::Mat flat = sensor.flat_frame(2e7, 300.0, 64, 100);
  Preprocessor pre(cam, flat);
  ASSERT_TRUE(pre.flat_field().per_pixel);
  const Bracket b = take(sensor, truth, {62.5, 250.0, 1000.0}, 21);
  PreprocessedImage out;
  pre.run(b.frames, b.exposures, out);
  const cv::Rect centre(32, 32, 64, 64);  // small vignetting, so the signal levels are as planned
  cv::Scalar mean, sd;
  cv::meanStdDev(out.radiance(centre), mean, sd);
  const SensorModel sm = pre.sensor();
  auto var_r = [&](double t) { return (value * t * 1e-6 + sm.signal_independent_variance_e2(t)) / (t * t * 1e-12); };
  const double expected = 1.0 / std::sqrt(1.0 / var_r(62.5) + 1.0 / var_r(250.0));
  EXPECT_NEAR(mean[0] / value, 1.0, 0.005);
  EXPECT_NEAR(sd[0] / expected, 1.0, 0.1) << "scatter " << sd[0] << " expected " << expected;
}

// Rows are split over OpenCV's thread pool: any thread count gives the same bits. The width
// is not a multiple of the merge's 256-pixel chunk, so the chunk tails are covered too.
// A 700x300 camera (no multiple of the tonemap's 16 px block: the edge tiles are partial) and
// a 4-frame bracket of a patch scene over five decades.
CameraModel camera_700x300() { return test::small_camera(test::icd().camera, 700, 300); }
Bracket patch_bracket(const CameraModel& cam, uint64_t seed) {
  const test::SyntheticSensor sensor(cam);
  std::vector<std::pair<cv::Rect, double>> patches;
  const cv::Mat truth = patch_scene(cam.width, cam.height, 20, 3e3, 3e8, patches);
  return take(sensor, truth, {30.0, 125.0, 500.0, 2000.0}, seed);
}

TEST(HdrMerge, PreprocessingIsTheSameAtOneAndTwoThreads) {
  const CameraModel cam = camera_700x300();
  const Bracket b = patch_bracket(cam, 5);
  PreprocessOptions opt;
  opt.tonemap_depth = CV_8U;
  opt.undistort = true;
  Preprocessor pre(cam, cv::Mat(), opt);
  const int threads = cv::getNumThreads();
  PreprocessedImage one, two;
  cv::setNumThreads(1);
  pre.run(b.frames, b.exposures, one);
  cv::setNumThreads(2);
  pre.run(b.frames, b.exposures, two);
  cv::setNumThreads(threads);
  auto same = [](const cv::Mat& a, const cv::Mat& c) { return cv::norm(a, c, cv::NORM_INF) == 0.0; };
  EXPECT_TRUE(same(one.radiance, two.radiance));
  EXPECT_TRUE(same(one.flags, two.flags));
  EXPECT_TRUE(same(one.tonemapped, two.tonemapped));
  EXPECT_TRUE(same(one.undistorted, two.undistorted));
  EXPECT_EQ(one.merge.saturated_everywhere, two.merge.saturated_everywhere);
  EXPECT_EQ(one.merge.dark_everywhere, two.merge.dark_everywhere);
}

// The merge pass makes the tonemap's log radiance and block means itself (Preprocessor::run);
// the tonemapped image must be the same bits as Tonemapper::apply on the merged radiance.
TEST(HdrMerge, FusedLogPassGivesTheTonemapperSameBits) {
  const CameraModel cam = camera_700x300();
  const Bracket b = patch_bracket(cam, 6);
  for (const int depth : {CV_32F, CV_8U}) {
    PreprocessOptions opt;
    opt.tonemap_depth = depth;
    Preprocessor pre(cam, cv::Mat(), opt);
    PreprocessedImage fused;
    pre.run(b.frames, b.exposures, fused);
    Tonemapper separate(opt.tonemap);
    cv::Mat tonemapped;
    const TonemapStats st = separate.apply(fused.radiance, fused.merge.radiance_floor_e_per_s, tonemapped, depth);
    EXPECT_EQ(cv::norm(fused.tonemapped, tonemapped, cv::NORM_INF), 0.0) << "depth " << depth;
    EXPECT_EQ(st.black_log2, fused.tonemap.black_log2);
    EXPECT_EQ(st.white_log2, fused.tonemap.white_log2);
    EXPECT_EQ(st.base_compression, fused.tonemap.base_compression);
  }
  // A log radiance made for another block size is refused by name.
  HdrMerger merger(SensorModel::from_camera(cam));
  LogRadiance log;
  log.block = 8;
  cv::Mat radiance, flags, out;
  merger.merge(b.frames, b.exposures, nullptr, radiance, flags, &log);
  EXPECT_EQ(log.block_mean.size(), cv::Size(88, 38));
  Tonemapper tm;
  EXPECT_THROW(
      {
        try {
          tm.apply_log(log, out);
        } catch (const PreprocessError& e) {
          EXPECT_NE(std::string(e.what()).find("block means over 8 px"), std::string::npos) << e.what();
          throw;
        }
      },
      PreprocessError);
}

TEST(HdrMerge, BadInputNamesTheFault) {
  const CameraModel cam = test::small_camera(test::icd().camera, 64, 48);
  Preprocessor pre(cam);
  PreprocessedImage out;
  const cv::Mat ok(48, 64, CV_16U, cv::Scalar(500));
  const cv::Mat small(40, 64, CV_16U, cv::Scalar(500));
  auto expect_error = [&](std::vector<cv::Mat> frames, std::vector<double> t, const std::string& needle) {
    try {
      pre.run(frames, t, out);
      ADD_FAILURE() << "no error for " << needle;
    } catch (const PreprocessError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_error({ok, small}, {10, 40}, "frame 1 is 64x40 but frame 0 is 64x48");
  expect_error({ok, ok}, {10, 0}, "exposure of frame 1 is 0");
  expect_error({ok, ok}, {-5, 10}, "exposure of frame 0 is -5");
  expect_error({}, {}, "no frames");
  expect_error({small, small}, {1, 2}, "camera model is 64x48");
  const cv::Mat eight(48, 64, CV_8U, cv::Scalar(5));
  expect_error({eight}, {10}, "frame 0 must be a 16-bit");
  const cv::Mat clipped(48, 64, CV_16U, cv::Scalar(4095));
  expect_error({clipped, clipped}, {10, 20}, "saturated everywhere");
  EXPECT_THROW(Preprocessor(cam, small), PreprocessError);
  try {
    Preprocessor bad(cam, small);
  } catch (const PreprocessError& e) {
    EXPECT_NE(std::string(e.what()).find("flat-field frame is 64x40 but the camera is 64x48"), std::string::npos)
        << e.what();
  }
}

// Brackets of up to 8 frames take a loop compiled for their frame count; it must give the
// general loop's bits (radiance, flags, log radiance, block means, counts) for every count,
// with the flat field fused, frames in any order, saturated and dark pixels present. Nine
// frames take the general loop either way.
TEST(HdrMerge, FixedCountLoopsGiveTheGeneralLoopsBits) {
  const CameraModel cam = camera_700x300();
  const test::SyntheticSensor sensor(cam);
  std::vector<std::pair<cv::Rect, double>> patches;
  const cv::Mat truth = patch_scene(cam.width, cam.height, 20, 3e1, 3e9, patches);
  const FlatField flat = flat_field_from_vignetting(cam);
  const SensorModel sm = SensorModel::from_camera(cam);
  int64_t total_sat = 0, total_dark = 0;
  for (int n = 1; n <= 9; ++n) {
    std::vector<double> exposures;
    for (int k = 0; k < n; ++k) exposures.push_back(20.0 * std::pow(4.0, (k * 5) % n));  // not sorted
    const Bracket b = take(sensor, truth, exposures, 40 + static_cast<uint64_t>(n));
    MergeOptions fixed_opt, general_opt;
    general_opt.fixed_count_loops = false;
    HdrMerger fixed(sm, fixed_opt), general(sm, general_opt);
    cv::Mat r1, f1, r2, f2;
    LogRadiance l1, l2;
    const MergeStats s1 = fixed.merge(b.frames, b.exposures, &flat, r1, f1, &l1);
    const MergeStats s2 = general.merge(b.frames, b.exposures, &flat, r2, f2, &l2);
    EXPECT_TRUE(same(r1, r2)) << n << " frames";
    EXPECT_TRUE(same(f1, f2)) << n << " frames";
    EXPECT_TRUE(same(l1.log, l2.log)) << n << " frames";
    EXPECT_TRUE(same(l1.block_mean, l2.block_mean)) << n << " frames";
    EXPECT_EQ(s1.saturated_everywhere, s2.saturated_everywhere);
    EXPECT_EQ(s1.dark_everywhere, s2.dark_everywhere);
    total_sat += s1.saturated_everywhere;
    total_dark += s1.dark_everywhere;
  }
  EXPECT_GT(total_sat, 0);  // both kinds of flag were exercised
  EXPECT_GT(total_dark, 0);
}

// Every instruction set the CPU has (baseline, AVX2 vector kernel, AVX-512 vector kernel)
// gives the same bits for every bracket size, with and without a flat field, on a width
// that leaves a tail for the kernels (700: 700 % 16 = 12) and rows whose alignment takes
// the kernel on some rows and the chunk loops on others, and on an aligned width (704).
// The levels the CPU lacks fall back to the best it has (the ctest entries with
// STA_SIMD_DISABLE_AVX512 / STA_SIMD_DISABLE_AVX2 run this on one machine with fewer).
TEST(HdrMerge, EveryInstructionSetGivesTheSameBits) {
  int64_t total_sat = 0, total_dark = 0;
  for (const int width : {700, 704}) {
    const CameraModel cam = test::small_camera(test::icd().camera, width, 120);
    const test::SyntheticSensor sensor(cam);
    std::vector<std::pair<cv::Rect, double>> patches;
    const cv::Mat truth = patch_scene(cam.width, cam.height, 20, 3e1, 3e9, patches);
    const FlatField flat = flat_field_from_vignetting(cam);
    const SensorModel sm = SensorModel::from_camera(cam);
    for (int n = 1; n <= 9; ++n) {
      std::vector<double> exposures;
      for (int k = 0; k < n; ++k) exposures.push_back(20.0 * std::pow(4.0, (k * 5) % n));
      const Bracket b = take(sensor, truth, exposures, 70 + static_cast<uint64_t>(n));
      for (const FlatField* ff : {&flat, static_cast<const FlatField*>(nullptr)}) {
        cv::Mat r0, f0;
        LogRadiance l0;
        MergeOptions base_opt;
        base_opt.max_isa = simd::Isa::kBaseline;
        const MergeStats s0 = HdrMerger(sm, base_opt).merge(b.frames, b.exposures, ff, r0, f0, &l0);
        total_sat += s0.saturated_everywhere;
        total_dark += s0.dark_everywhere;
        for (const simd::Isa isa : {simd::Isa::kAvx2, simd::Isa::kAvx512}) {
          MergeOptions opt;
          opt.max_isa = isa;
          cv::Mat r, f;
          LogRadiance l;
          const MergeStats st = HdrMerger(sm, opt).merge(b.frames, b.exposures, ff, r, f, &l);
          const std::string what = std::to_string(n) + " frames, width " + std::to_string(width) + ", " +
                                   simd::isa_name(simd::isa_up_to(isa)) + (ff ? ", flat" : ", no flat");
          EXPECT_TRUE(same(r, r0)) << what;
          EXPECT_TRUE(same(f, f0)) << what;
          EXPECT_TRUE(same(l.log, l0.log)) << what;
          EXPECT_TRUE(same(l.block_mean, l0.block_mean)) << what;
          EXPECT_EQ(st.saturated_everywhere, s0.saturated_everywhere) << what;
          EXPECT_EQ(st.dark_everywhere, s0.dark_everywhere) << what;
        }
      }
    }
  }
  EXPECT_GT(total_sat, 0);
  EXPECT_GT(total_dark, 0);
  RecordProperty("best_isa", simd::isa_name(simd::best_isa()));
}

// The log image's short polynomial (fast_log.hpp, kLogPolyShort) against the exact ln over 11
// decades: measured 1.35e-6 at most (Cephes' 9 terms: 0.98e-6, float's rounding there); the
// bound, 2e-6, is 1.5 times that: a wrong coefficient fails, while an 8-bit level is about
// 1/40 of a natural-log unit. The vector kernels give these bits (EveryInstructionSet...).
TEST(HdrMerge, LogImageIsWithinTwoMillionthsOfLn) {
  std::vector<float> in, out;
  for (double v = 1.0; v < 1e11; v *= 1.0000037) in.push_back(static_cast<float>(v));
  out.resize(in.size());
  log_floor_span(in.data(), 0.5f, static_cast<int>(in.size()), out.data());
  double worst = 0.0;
  for (size_t i = 0; i < in.size(); ++i) worst = std::max(worst, std::abs(out[i] - std::log(static_cast<double>(in[i]))));
  char text[32];
  std::snprintf(text, sizeof text, "%.3g", worst);
  RecordProperty("worst_abs_error", text);
  EXPECT_LT(worst, 2e-6) << in.size() << " values";
  EXPECT_GT(in.size(), 6000000u);
}

}  // namespace
}  // namespace sta::preprocess
