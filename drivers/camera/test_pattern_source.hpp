// A frame source of KNOWN radiance: a grid of uniform patches whose photo-electron rates
// are log-spaced over several decades (the brightest clip at full well even at short
// exposures), passed through the ICD sensor model exactly:
//   e = Poisson((rate * prnu + dark) * t) + N(0, read_noise), clipped at full well,
//   raw = black + e * gain / gain_e_per_dn, rounded and clipped to the bit depth.
// Noise is deterministic from (seed, frame_index, row): the same request gives the same image.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "drivers/camera/frame_source.hpp"

#include <vector>

namespace sta {

struct TestPatternOptions {
  int width = 0, height = 0;         // 0 = the ICD sensor size
  int patch_columns = 6, patch_rows = 4;
  double min_rate_e_per_s = 1.0e2;   // darkest patch
  double max_rate_e_per_s = 1.0e7;   // brightest patch: clips above ~1 ms
  uint64_t seed = 1;
};

class TestPatternSource final : public FrameSource {
 public:
  explicit TestPatternSource(const CameraModel& model, const TestPatternOptions& options = {});

  cv::Mat render(const FrameRequest& request) override;
  [[nodiscard]] int width() const override { return width_; }
  [[nodiscard]] int height() const override { return height_; }

  // The known scene: patch i covers patch_rect(i) and collects patch_rate(i) e-/s (before PRNU).
  [[nodiscard]] int patch_count() const { return options_.patch_columns * options_.patch_rows; }
  [[nodiscard]] cv::Rect patch_rect(int i) const;
  [[nodiscard]] double patch_rate(int i) const;
  [[nodiscard]] double rate_e_per_s(int x, int y) const { return rate_.at<float>(y, x); }  // before PRNU
  [[nodiscard]] double prnu(int x, int y) const { return prnu_.at<float>(y, x); }

  // Noise-free expectation of a pixel's DN (before quantisation) for this model.
  [[nodiscard]] double expected_dn(double rate_e_per_s, double exposure_us, double gain) const;

 private:
  CameraModel model_;
  TestPatternOptions options_;
  int width_, height_;
  cv::Mat_<float> rate_;  // e-/s per pixel, before PRNU
  cv::Mat prnu_;  // CV_32F fixed-pattern gain, mean 1, rms model_.prnu_rms
};

}  // namespace sta
