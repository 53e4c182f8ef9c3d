#include "algorithms/preprocess/exposure_control.hpp"
#include "algorithms/preprocess/hdr_merge.hpp"
#include "tests/algorithms/preprocess/synthetic_sensor.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace sta::preprocess {
namespace {

// A textured face (albedo-like 0.2..1) at `brightness` e-/s, with optional tiny glints
// (sun on metal: `glint_fraction` of the pixels at 1000x) and a shadowed part `shadow_ratio`
// darker over `shadow_share` of the image.
cv::Mat scene(const CameraModel& cam, double brightness, double glint_fraction = 0.0, double shadow_ratio = 1.0,
              double shadow_share = 0.0, uint64_t seed = 3) {
  cv::Mat r(cam.height, cam.width, CV_32F);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.2, 1.0), g(0.0, 1.0);
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      double v = brightness * u(rng);
      if (x < shadow_share * cam.width) v /= shadow_ratio;
      if (g(rng) < glint_fraction) v = brightness * 1000.0;
      r.at<float>(y, x) = static_cast<float>(v);
    }
  return r;
}

struct AeRun {
  ExposurePlan plan;
  std::vector<cv::Mat> frames;  // the bracket's frames, in plan order
};

AeRun run_controller(const test::SyntheticSensor& sensor, const cv::Mat& radiance, double start_us) {
  const CameraModel& cam = sensor.camera();
  const SensorModel sm = SensorModel::from_camera(cam);
  ExposureController ctl(sm, cam.exposure_min_us, cam.exposure_max_us);
  FrameStatisticsCalculator calc(sm, ctl.options().statistics);
  ctl.start(start_us);
  AeRun run;
  uint64_t seed = 1;
  while (auto t = ctl.next_exposure()) {
    const cv::Mat f = sensor.expose(radiance, *t, seed++);
    ctl.feed(calc.compute(f, *t));
    run.frames.push_back(f);
    if (ctl.plan().frames.size() > 40) break;
  }
  run.plan = ctl.plan();
  // The bracket: the frame at t_highlight (the search's last) and the bracket phase's frames.
  std::vector<cv::Mat> bracket(run.frames.end() - static_cast<std::ptrdiff_t>(run.plan.bracket_us.size()), run.frames.end());
  run.frames = bracket;
  return run;
}

TEST(ExposureControl, ConvergesWithinTheBoundFromAnyStartAndBrightness) {
  const CameraModel cam = test::small_camera(test::icd().camera, 96, 72);
  const test::SyntheticSensor sensor(cam);
  const SensorModel sm = SensorModel::from_camera(cam);
  const ExposureController probe(sm, cam.exposure_min_us, cam.exposure_max_us);
  const int bound = probe.highlight_frame_bound();
  FrameStatisticsCalculator calc(sm);
  int worst = 0, runs = 0;
  for (double brightness : {3e1, 1e3, 3e4, 1e6, 3e7, 3e8, 1e11}) {  // 9+ decades, both ends beyond the limits
    const cv::Mat r = scene(cam, brightness, 0.0004);
    for (double start : {10.0, 100.0, 1e3, 1e4, 1e5, 1e6, 2e6}) {
      const AeRun run = run_controller(sensor, r, start);
      const ExposurePlan& p = run.plan;
      ++runs;
      worst = std::max(worst, p.highlight_frames);
      EXPECT_LE(p.highlight_frames, bound) << "brightness " << brightness << " start " << start;
      EXPECT_TRUE(p.highlight_converged);
      const FrameStatistics at = calc.compute(sensor.expose(r, p.t_highlight_us, 999), p.t_highlight_us);
      const double clip_signal = sm.clip_dn - sm.offset_dn(p.t_highlight_us);
      if (p.highlight_limit_hit) {
        EXPECT_DOUBLE_EQ(p.t_highlight_us, cam.exposure_min_us);
        EXPECT_GT(at.saturated_fraction(), 0.001);
      } else {
        EXPECT_LE(at.saturated_fraction(), 0.0011) << "brightness " << brightness << " start " << start;
        if (p.dark_limit_hit)
          EXPECT_DOUBLE_EQ(p.t_highlight_us, cam.exposure_max_us);
        else
          EXPECT_GT(at.highlight_signal_dn, 0.55 * clip_signal) << "brightness " << brightness << " start " << start;
      }
      EXPECT_EQ(brightness >= 1e11, p.highlight_limit_hit);
      // Dark limit: even 2 s leaves the brightest face pixels under 0.6 of the clip signal.
      EXPECT_EQ(brightness <= 1e3, p.dark_limit_hit);
    }
  }
  std::printf("[figure] auto-exposure: %d runs (7 starts 10 us..2 s x 7 brightnesses over 9.5 decades), "
              "worst %d frames, bound %d\n", runs, worst, bound);
}

TEST(ExposureControl, FullShadowNeedsOneLongFrame) {
  const CameraModel cam = test::small_camera(test::icd().camera, 96, 72);
  const test::SyntheticSensor sensor(cam);
  const AeRun run = run_controller(sensor, scene(cam, 4e4 * 0.3), 1000.0);  // sky light only
  EXPECT_FALSE(run.plan.dark_limit_hit);
  EXPECT_EQ(run.plan.bracket_us.size(), 1u);
  EXPECT_GT(run.plan.t_highlight_us, 1e5);
}

TEST(ExposureControl, ShadowAcrossTheTargetGetsAX4BracketCoveringBothRegions) {
  const CameraModel cam = test::small_camera(test::icd().camera, 96, 72);
  const test::SyntheticSensor sensor(cam);
  const SensorModel sm = SensorModel::from_camera(cam);
  for (double ratio : {1e3, 3e3}) {
    const cv::Mat r = scene(cam, 1.2e6, 0.0, ratio, 0.4);
    const AeRun run = run_controller(sensor, r, 50.0);
    const ExposurePlan& p = run.plan;
    ASSERT_GE(p.bracket_us.size(), 4u) << "ratio " << ratio;
    EXPECT_FALSE(p.shadow_limit_hit);
    for (size_t i = 1; i < p.bracket_us.size(); ++i) EXPECT_NEAR(p.bracket_us[i] / p.bracket_us[i - 1], 4.0, 1e-9);
    EXPECT_DOUBLE_EQ(p.bracket_us.front(), p.t_highlight_us);
    EXPECT_DOUBLE_EQ(p.bracket_us.back(), p.t_shadow_us);
    // Merged, the bracket measures both regions: no flagged pixel, means within 2 %.
    HdrMerger merger(sm);
    cv::Mat rad, flags;
    merger.merge(run.frames, p.bracket_us, nullptr, rad, flags);
    const cv::Mat truth = r.mul(sensor.vignette());  // no flat: compare with what the pixels saw
    EXPECT_EQ(cv::countNonZero(flags), 0) << "ratio " << ratio;
    const cv::Rect shade(0, 0, static_cast<int>(0.4 * cam.width) - 1, cam.height);
    const cv::Rect sun(static_cast<int>(0.4 * cam.width) + 1, 0, cam.width - static_cast<int>(0.4 * cam.width) - 1,
                       cam.height);
    for (const cv::Rect& roi : {shade, sun}) {
      const double m = cv::mean(rad(roi))[0], t = cv::mean(truth(roi))[0];
      EXPECT_NEAR(m / t, 1.0, 0.02) << "ratio " << ratio;
    }
    std::printf("[figure] shadow 1:%.0f across the target: bracket of %zu frames %.4g..%.4g us%s\n", ratio,
                p.bracket_us.size(), p.bracket_us.front(), p.bracket_us.back(), p.bracket_extended ? " (extended)" : "");
  }
}

TEST(ExposureControl, SunOnMetalGlintsMayClipButNotTheFace) {
  const CameraModel cam = test::small_camera(test::icd().camera, 96, 72);
  const test::SyntheticSensor sensor(cam);
  const SensorModel sm = SensorModel::from_camera(cam);
  const cv::Mat r = scene(cam, 1e6, 0.0005);  // 0.05 % of the pixels at 1000x the face
  const AeRun run = run_controller(sensor, r, 2e6);
  FrameStatisticsCalculator calc(sm);
  const FrameStatistics at = calc.compute(sensor.expose(r, run.plan.t_highlight_us, 5), run.plan.t_highlight_us);
  EXPECT_LE(at.saturated_fraction(), 0.001);
  EXPECT_GT(at.highlight_signal_dn, 0.55 * (sm.clip_dn - sm.black_dn));  // the face, not the glints, sets it
}

TEST(ExposureControl, RejectsBadLimitsAndOptions) {
  const SensorModel sm = SensorModel::from_camera(test::icd().camera);
  EXPECT_THROW(ExposureController(sm, 0.0, 10.0), PreprocessError);
  EXPECT_THROW(ExposureController(sm, 100.0, 10.0), PreprocessError);
  ExposureControlOptions o;
  o.step = 1.0;
  EXPECT_THROW(ExposureController(sm, 10.0, 1e6, o), PreprocessError);
  ExposureController ctl(sm, 10.0, 1e6);
  ctl.start(100.0);
  FrameStatistics s;
  EXPECT_THROW(ctl.feed(s), PreprocessError);  // no exposure
}

}  // namespace
}  // namespace sta::preprocess
