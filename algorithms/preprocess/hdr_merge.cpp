#include "algorithms/preprocess/hdr_merge.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>

namespace sta::preprocess {

namespace {
std::string size_text(const cv::Size& s) { return std::to_string(s.width) + "x" + std::to_string(s.height); }
}  // namespace

void validate_bracket(std::span<const cv::Mat> frames, std::span<const double> exposures_us, cv::Size expected) {
  if (frames.empty()) throw PreprocessError("bracket has no frames");
  if (frames.size() != exposures_us.size())
    throw PreprocessError("bracket has " + std::to_string(frames.size()) + " frames but " +
                          std::to_string(exposures_us.size()) + " exposures");
  for (size_t i = 0; i < frames.size(); ++i) {
    const std::string name = "frame " + std::to_string(i);
    if (frames[i].empty()) throw PreprocessError(name + " is empty");
    if (frames[i].type() != CV_16UC1)
      throw PreprocessError(name + " must be a 16-bit single-channel image of raw DN (CV_16UC1)");
    if (frames[i].size() != frames[0].size())
      throw PreprocessError(name + " is " + size_text(frames[i].size()) + " but frame 0 is " +
                            size_text(frames[0].size()) + ": all frames of a bracket must have the same size");
    if (!(std::isfinite(exposures_us[i]) && exposures_us[i] > 0.0))
      throw PreprocessError("exposure of " + name + " is " + std::to_string(exposures_us[i]) +
                            " us: it must be > 0");
  }
  if (!expected.empty() && frames[0].size() != expected)
    throw PreprocessError("frames are " + size_text(frames[0].size()) + " but the camera model is " +
                          size_text(expected));
}

HdrMerger::HdrMerger(const SensorModel& sensor, MergeOptions options) : sensor_(sensor), options_(options) {
  if (!(options_.predicted_saturation_fraction > 0.0 && options_.predicted_saturation_fraction <= 1.0))
    throw PreprocessError("merge option predicted_saturation_fraction must lie in (0, 1]");
  if (!(options_.dark_snr >= 0.0)) throw PreprocessError("merge option dark_snr must be >= 0");
}

MergeStats HdrMerger::merge(std::span<const cv::Mat> frames, std::span<const double> exposures_us,
                            const FlatField* flat, cv::Mat& radiance, cv::Mat& flags) {
  validate_bracket(frames, exposures_us);
  const cv::Size size = frames[0].size();
  if (flat && flat->inverse_response.size() != size)
    throw PreprocessError("flat-field map is " + size_text(flat->inverse_response.size()) + " but the frames are " +
                          size_text(size));
  const int n = static_cast<int>(frames.size());
  const int w = size.width;

  order_.resize(n);
  std::iota(order_.begin(), order_.end(), 0);
  std::stable_sort(order_.begin(), order_.end(), [&](int a, int b) { return exposures_us[a] < exposures_us[b]; });

  // Per-frame constants, in the sorted order.
  struct FrameConst {
    const cv::Mat* image;
    float offset;        // DN: black + dark current
    float t;             // us
    float e_per_us;      // gain / t: signal DN -> electrons per microsecond
    float var0;          // e^2: read + quantisation + dark shot noise
    float pred_limit;    // signal DN of the previous frame above which this frame is not used
    float sat_dn;        // raw DN at or above which the frame itself is clipped
  };
  std::vector<FrameConst> fc(n);  // n is a handful; one small allocation per call, not per pixel
  const double sat_dn = sensor_.saturation_dn();
  for (int k = 0; k < n; ++k) {
    const int i = order_[k];
    const double t = exposures_us[i];
    FrameConst& c = fc[k];
    c.image = &frames[i];
    c.offset = static_cast<float>(sensor_.offset_dn(t));
    c.t = static_cast<float>(t);
    c.e_per_us = static_cast<float>(sensor_.gain_e_per_dn / t);
    c.var0 = static_cast<float>(sensor_.signal_independent_variance_e2(t));
    c.sat_dn = static_cast<float>(sat_dn);
    const double clip_signal = sensor_.clip_dn - sensor_.offset_dn(t);
    c.pred_limit = k == 0 ? 0.0f
                          : static_cast<float>(options_.predicted_saturation_fraction * clip_signal *
                                               exposures_us[order_[k - 1]] / t);
  }
  const float dark_limit_dn = static_cast<float>(sensor_.signal_for_snr_dn(options_.dark_snr, exposures_us[order_[n - 1]]));
  const float sat_lower_bound = static_cast<float>((sat_dn - fc[0].offset) * fc[0].e_per_us * 1e6);

  radiance.create(size, CV_32F);
  flags.create(size, CV_8U);
  prev_signal_.resize(w);
  rhat_.resize(w);
  best_signal_.resize(w);
  num_.resize(w);
  den_.resize(w);
  used_.resize(static_cast<size_t>(w) * n);

  MergeStats stats;
  stats.pixels = static_cast<int64_t>(size.area());
  stats.radiance_floor_e_per_s =
      std::sqrt(sensor_.signal_independent_variance_e2(fc[n - 1].t)) / fc[n - 1].t * 1e6;

  float* prev = prev_signal_.data();
  float* rhat = rhat_.data();
  float* best = best_signal_.data();
  float* num = num_.data();
  float* den = den_.data();
  const float gain = static_cast<float>(sensor_.gain_e_per_dn);
  // All row buffers are float and every select is an arithmetic blend with a 0/1 factor
  // (a ternary on floats stays a branch under -ftrapping-math), so each loop vectorises.
  for (int y = 0; y < size.height; ++y) {
    // Pass 1, shortest to longest: which frames are used, and R^ from the longest used one.
    for (int k = 0; k < n; ++k) {
      const FrameConst& c = fc[k];
      const uint16_t* dn = c.image->ptr<uint16_t>(y);
      float* used = used_.data() + static_cast<size_t>(k) * w;
      const float off = c.offset, sat = c.sat_dn, pred = c.pred_limit, e_per_us = c.e_per_us;
      if (k == 0) {
        for (int x = 0; x < w; ++x) {
          const float v = static_cast<float>(dn[x]);
          const float s = v - off;
          const float u = static_cast<float>(v < sat);
          used[x] = u;
          prev[x] = u * s + (1.0f - u) * 1e30f;  // an unused frame predicts "saturated" for the next
          rhat[x] = u * s * e_per_us;
          best[x] = u * s;
        }
      } else {
        for (int x = 0; x < w; ++x) {
          const float v = static_cast<float>(dn[x]);
          const float s = v - off;
          const float u = static_cast<float>(prev[x] < pred) * static_cast<float>(v < sat);
          used[x] = u;
          prev[x] = u * s + (1.0f - u) * 1e30f;
          rhat[x] = u * (s * e_per_us) + (1.0f - u) * rhat[x];
          best[x] = u * s + (1.0f - u) * best[x];
        }
      }
    }
    // Pass 2: inverse-variance weights with the shared estimate R^.
    for (int x = 0; x < w; ++x) {
      num[x] = 0.0f;
      den[x] = 0.0f;
      rhat[x] = std::max(rhat[x], 0.0f);
    }
    for (int k = 0; k < n; ++k) {
      const FrameConst& c = fc[k];
      const uint16_t* dn = c.image->ptr<uint16_t>(y);
      const float* used = used_.data() + static_cast<size_t>(k) * w;
      const float t = c.t, var0 = c.var0, off = c.offset;
      for (int x = 0; x < w; ++x) {
        const float inv_var = used[x] / (rhat[x] * t + var0);
        const float s_e = (static_cast<float>(dn[x]) - off) * gain;
        num[x] += t * s_e * inv_var;  // w_i R_i = t^2/var * s_e/t
        den[x] += t * t * inv_var;
      }
    }
    // Pass 3: radiance (e-/s at the optical centre, flat-fielded), then flags.
    float* out = radiance.ptr<float>(y);
    const float* inv_resp = flat ? flat->inverse_response.ptr<float>(y) : nullptr;
    for (int x = 0; x < w; ++x) {
      const float ok = static_cast<float>(den[x] > 0.0f);
      out[x] = ok * (std::max(num[x] / std::max(den[x], 1e-30f), 0.0f) * 1e6f) + (1.0f - ok) * sat_lower_bound;
    }
    if (inv_resp)
      for (int x = 0; x < w; ++x) out[x] *= inv_resp[x];
    uint8_t* fl = flags.ptr<uint8_t>(y);
    int n_sat = 0, n_dark = 0;
    static_assert(kPixelSaturated == 1 && kPixelDark == 2);
    for (int x = 0; x < w; ++x) {
      const int sat = den[x] <= 0.0f;
      const int dark = (1 - sat) & static_cast<int>(best[x] < dark_limit_dn);
      fl[x] = static_cast<uint8_t>(sat + 2 * dark);
      n_sat += sat;
      n_dark += dark;
    }
    stats.saturated_everywhere += n_sat;
    stats.dark_everywhere += n_dark;
  }
  if (stats.saturated_everywhere == stats.pixels)
    throw PreprocessError("all " + std::to_string(n) + " frames are saturated everywhere (shortest exposure " +
                          std::to_string(fc[0].t) + " us): nothing to merge");
  return stats;
}

}  // namespace sta::preprocess
