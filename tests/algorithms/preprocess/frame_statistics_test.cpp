#include "algorithms/preprocess/frame_statistics.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

namespace sta::preprocess {
namespace {

// The statistics straight from the pixels (sorted copy for the quantiles), independent of
// the calculator's banded, interleaved histogram.
FrameStatistics reference(const FrameStatisticsCalculator& calc, const cv::Mat& dn, double exposure_us) {
  std::vector<uint16_t> v;
  for (int y = 0; y < dn.rows; ++y) v.insert(v.end(), dn.ptr<uint16_t>(y), dn.ptr<uint16_t>(y) + dn.cols);
  std::sort(v.begin(), v.end());
  const auto& o = calc.options();
  const double offset = calc.sensor().offset_dn(exposure_us);
  const double floor_dn = offset + calc.noise_floor_dn(exposure_us);
  FrameStatistics st;
  st.exposure_us = exposure_us;
  st.pixels = static_cast<int64_t>(v.size());
  int64_t sum = 0;
  for (uint16_t d : v) {
    st.saturated += d >= calc.sensor().saturation_dn();
    st.in_noise_floor += d < floor_dn;
    sum += d;
  }
  const auto hi_rank = static_cast<size_t>(std::floor((1.0 - o.highlight_clip_fraction) * (st.pixels - 1)));
  const auto lo_rank = static_cast<size_t>(std::floor(o.shadow_fraction * (st.pixels - 1)));
  st.highlight_signal_dn = v[hi_rank] - offset;
  st.shadow_signal_dn = v[lo_rank] - offset;
  st.mean_signal_dn = static_cast<double>(sum) / static_cast<double>(st.pixels) - offset;
  st.min_dn = v.front();
  st.max_dn = v.back();
  return st;
}

void expect_same(const FrameStatistics& a, const FrameStatistics& b) {
  EXPECT_EQ(a.pixels, b.pixels);
  EXPECT_EQ(a.saturated, b.saturated);
  EXPECT_EQ(a.in_noise_floor, b.in_noise_floor);
  EXPECT_EQ(a.highlight_signal_dn, b.highlight_signal_dn);
  EXPECT_EQ(a.shadow_signal_dn, b.shadow_signal_dn);
  EXPECT_DOUBLE_EQ(a.mean_signal_dn, b.mean_signal_dn);
  EXPECT_EQ(a.min_dn, b.min_dn);
  EXPECT_EQ(a.max_dn, b.max_dn);
}

// Frames that exercise the counting: full 16-bit range, a narrow noisy span, long runs of one
// value (flat and saturated areas), odd widths (the interleave's tail), a single row, a
// constant frame and a non-continuous ROI; with OpenCV's threads and with one thread.
TEST(FrameStatistics, CountsEqualAPlainCountOfThePixels) {
  const SensorModel sm = SensorModel::from_camera(test::icd().camera);
  FrameStatisticsCalculator calc(sm);
  std::mt19937_64 rng(11);
  std::vector<cv::Mat> frames;
  auto random_frame = [&](int rows, int cols, int lo, int hi) {
    cv::Mat m(rows, cols, CV_16UC1);
    std::uniform_int_distribution<int> u(lo, hi);
    for (int y = 0; y < rows; ++y)
      for (int x = 0; x < cols; ++x) m.at<uint16_t>(y, x) = static_cast<uint16_t>(u(rng));
    return m;
  };
  frames.push_back(random_frame(203, 317, 0, 65535));
  frames.push_back(random_frame(800, 641, 180, 260));
  cv::Mat runs = random_frame(300, 403, 200, 4095);
  runs(cv::Rect(0, 0, 403, 150)).setTo(220);
  runs(cv::Rect(50, 200, 100, 60)).setTo(static_cast<int>(sm.saturation_dn()));
  frames.push_back(runs);
  frames.push_back(random_frame(1, 5, 100, 110));
  frames.push_back(cv::Mat(64, 64, CV_16UC1, cv::Scalar(1000)));
  frames.push_back(frames[1](cv::Rect(3, 7, 301, 211)));  // ROI: rows not contiguous
  const int threads = cv::getNumThreads();
  for (int t : {threads, 1, 3}) {
    cv::setNumThreads(t);
    for (const cv::Mat& f : frames) {
      SCOPED_TRACE(::testing::Message() << f.cols << "x" << f.rows << " threads " << t);
      for (double exposure : {100.0, 20000.0}) expect_same(calc.compute(f, exposure), reference(calc, f, exposure));
    }
  }
  cv::setNumThreads(threads);
}

TEST(FrameStatistics, RefusesAFrameThatIsNotRaw) {
  FrameStatisticsCalculator calc(SensorModel::from_camera(test::icd().camera));
  EXPECT_THROW(calc.compute(cv::Mat(4, 4, CV_8UC1, cv::Scalar(0)), 100.0), PreprocessError);
  EXPECT_THROW(calc.compute(cv::Mat(4, 4, CV_16UC1, cv::Scalar(0)), 0.0), PreprocessError);
}


}  // namespace
}  // namespace sta::preprocess
