#include "drivers/camera/test_pattern_source.hpp"

#include "drivers/camera/camera.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

namespace sta {
namespace {

uint64_t splitmix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

}  // namespace

TestPatternSource::TestPatternSource(const CameraModel& model, const TestPatternOptions& options)
    : model_(model),
      options_(options),
      width_(options.width > 0 ? options.width : model.width),
      height_(options.height > 0 ? options.height : model.height) {
  if (width_ <= 0 || height_ <= 0)
    throw CameraError(CameraErrorKind::invalid_parameter,
                      "test pattern: sensor size " + std::to_string(width_) + "x" + std::to_string(height_) +
                          " is not positive");
  if (options_.patch_columns <= 0 || options_.patch_rows <= 0 || options_.patch_columns > width_ ||
      options_.patch_rows > height_)
    throw CameraError(CameraErrorKind::invalid_parameter, "test pattern: patch grid does not fit the sensor");
  if (!(options_.min_rate_e_per_s > 0.0) || !(options_.max_rate_e_per_s >= options_.min_rate_e_per_s))
    throw CameraError(CameraErrorKind::invalid_parameter,
                      "test pattern: need 0 < min_rate_e_per_s <= max_rate_e_per_s");
  // PRNU is fixed pattern: it depends on the seed only, never on the frame.
  prnu_.create(height_, width_, CV_32F);
  std::mt19937_64 rng(splitmix64(options_.seed ^ 0x5052'4e55ULL));
  std::normal_distribution<float> n(1.0f, static_cast<float>(model_.prnu_rms));
  for (int y = 0; y < height_; ++y)
    for (int x = 0; x < width_; ++x) prnu_.at<float>(y, x) = n(rng);
  rate_.create(height_, width_);
  for (int i = 0; i < patch_count(); ++i) rate_(patch_rect(i)).setTo(patch_rate(i));
}

cv::Rect TestPatternSource::patch_rect(int i) const {
  const int cx = i % options_.patch_columns, cy = i / options_.patch_columns;
  const int x0 = cx * width_ / options_.patch_columns, x1 = (cx + 1) * width_ / options_.patch_columns;
  const int y0 = cy * height_ / options_.patch_rows, y1 = (cy + 1) * height_ / options_.patch_rows;
  return {x0, y0, x1 - x0, y1 - y0};
}

double TestPatternSource::patch_rate(int i) const {
  const int n = patch_count();
  if (n == 1) return options_.min_rate_e_per_s;
  const double f = static_cast<double>(i) / (n - 1);
  return options_.min_rate_e_per_s * std::pow(options_.max_rate_e_per_s / options_.min_rate_e_per_s, f);
}

double TestPatternSource::expected_dn(double rate, double exposure_us, double gain) const {
  const double electrons =
      std::min(model_.full_well_e, (rate + model_.dark_current_e_per_s) * exposure_us * 1e-6);
  return std::min<double>(model_.max_dn(), model_.black_level_dn + electrons * gain / model_.gain_e_per_dn);
}

cv::Mat TestPatternSource::render(const FrameRequest& r) {
  const int rw = r.roi_width > 0 ? r.roi_width : width_ - r.roi_x;
  const int rh = r.roi_height > 0 ? r.roi_height : height_ - r.roi_y;
  if (r.roi_x < 0 || r.roi_y < 0 || rw <= 0 || rh <= 0 || r.roi_x + rw > width_ || r.roi_y + rh > height_)
    throw CameraError(CameraErrorKind::invalid_parameter, "test pattern: ROI outside the sensor");
  if (!(r.exposure_us > 0.0) || !(r.gain > 0.0))
    throw CameraError(CameraErrorKind::invalid_parameter, "test pattern: exposure and gain must be positive");

  const double t_s = r.exposure_us * 1e-6;
  const double dn_per_e = r.gain / model_.gain_e_per_dn;
  const double max_dn = model_.max_dn();
  const double full_well = model_.full_well_e;
  cv::Mat out(rh, rw, CV_16UC1);
  std::normal_distribution<double> read(0.0, model_.read_noise_e);
  std::poisson_distribution<long> shot;
  for (int row = 0; row < rh; ++row) {
    const int y = r.roi_y + row;
    std::mt19937_64 rng(splitmix64(splitmix64(options_.seed) ^ splitmix64(r.frame_index * 0x10001ULL + 7) ^
                                   static_cast<uint64_t>(y)));
    auto* dst = out.ptr<uint16_t>(row);
    for (int col = 0; col < rw; ++col) {
      const int x = r.roi_x + col;
      const double mean =
          (static_cast<double>(rate_(y, x)) * prnu_.at<float>(y, x) + model_.dark_current_e_per_s) * t_s;
      double e;
      if (mean - 12.0 * std::sqrt(mean) > full_well + 12.0 * model_.read_noise_e) {
        e = full_well;  // certain to saturate: the Poisson draw cannot fall below full well
      } else {
        shot.param(std::poisson_distribution<long>::param_type(std::max(mean, 1e-12)));
        e = std::min(full_well, static_cast<double>(shot(rng)) + read(rng));
      }
      const double dn = std::round(model_.black_level_dn + e * dn_per_e);
      dst[col] = static_cast<uint16_t>(std::clamp(dn, 0.0, max_dn));
    }
  }
  return out;
}

}  // namespace sta
