#include "algorithms/preprocess/tonemap.hpp"

#include "algorithms/preprocess/sensor_model.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

namespace sta::preprocess {

namespace {
float quantile(std::vector<float>& v, double q) {
  const auto k = static_cast<size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}
}  // namespace

Tonemapper::Tonemapper(TonemapOptions options) : options_(options) {
  if (options_.base_block_px < 1) throw PreprocessError("tonemap option base_block_px must be >= 1");
  if (!(options_.base_sigma_px > 0)) throw PreprocessError("tonemap option base_sigma_px must be > 0");
  if (!(options_.base_range_stops > 0)) throw PreprocessError("tonemap option base_range_stops must be > 0");
  if (!(options_.black_quantile >= 0 && options_.black_quantile < options_.white_quantile &&
        options_.white_quantile <= 1))
    throw PreprocessError("tonemap options need 0 <= black_quantile < white_quantile <= 1");
  if (!(options_.base_edge_stops > 0)) throw PreprocessError("tonemap option base_edge_stops must be > 0");
  if (!(options_.headroom_stops >= 0)) throw PreprocessError("tonemap option headroom_stops must be >= 0");
  if (options_.quantile_stride < 1) throw PreprocessError("tonemap option quantile_stride must be >= 1");
}

TonemapStats Tonemapper::apply(const cv::Mat& radiance, double floor, cv::Mat& out, int out_depth) {
  if (radiance.empty() || radiance.type() != CV_32FC1)
    throw PreprocessError("tonemap input must be a non-empty CV_32F radiance image");
  if (out_depth != CV_32F && out_depth != CV_8U) throw PreprocessError("tonemap output depth must be CV_32F or CV_8U");
  if (!(floor > 0 && std::isfinite(floor))) throw PreprocessError("tonemap radiance floor must be > 0");
  const int w = radiance.cols, h = radiance.rows;

  // 1. log radiance.
  log_.create(h, w, CV_32F);
  const float fl = static_cast<float>(floor);
  for (int y = 0; y < h; ++y) {
    const float* r = radiance.ptr<float>(y);
    float* l = log_.ptr<float>(y);
    for (int x = 0; x < w; ++x) l[x] = fast_log2(std::max(r[x], fl));
  }

  // 2. base at low resolution.
  const int b = options_.base_block_px;
  const int lw = std::max(1, (w + b - 1) / b), lh = std::max(1, (h + b - 1) / b);
  cv::resize(log_, low_, cv::Size(lw, lh), 0, 0, cv::INTER_AREA);
  // Edge-aware at low resolution: a shadow boundary (many stops) stays a step in the base
  // instead of leaking a ramp tens of pixels into the regions on either side, where a ramp
  // would tilt the edges of bolts near it.
  const double sigma_low = options_.base_sigma_px / b;
  cv::bilateralFilter(low_, low_blur_, -1, options_.base_edge_stops, sigma_low, cv::BORDER_REPLICATE);

  TonemapStats st;
  samples_.assign(low_blur_.begin<float>(), low_blur_.end<float>());
  const double base_range = quantile(samples_, 0.99) - quantile(samples_, 0.01);
  st.base_compression = base_range > options_.base_range_stops ? options_.base_range_stops / base_range : 1.0;
  const float keep = static_cast<float>(1.0 - st.base_compression);  // share of B removed

  // Bilinear upsampling tables (pixel centres aligned, as cv::resize INTER_LINEAR).
  const double sx = static_cast<double>(w) / lw, sy = static_cast<double>(h) / lh;
  col_index_.resize(w);
  col_weight_.resize(w);
  for (int x = 0; x < w; ++x) {
    const double lx = std::clamp((x + 0.5) / sx - 0.5, 0.0, lw - 1.0);
    const int x0 = std::min(static_cast<int>(lx), std::max(lw - 2, 0));
    col_index_[x] = x0;
    col_weight_[x] = lw > 1 ? static_cast<float>(lx - x0) : 0.0f;
  }
  base_row_.resize(static_cast<size_t>(lw) + 1);
  auto base_row_at = [&](int y) {
    const double ly = std::clamp((y + 0.5) / sy - 0.5, 0.0, lh - 1.0);
    const int y0 = std::min(static_cast<int>(ly), std::max(lh - 2, 0));
    const int y1 = std::min(y0 + 1, lh - 1);
    const float fy = static_cast<float>(ly - y0);
    const float* r0 = low_blur_.ptr<float>(y0);
    const float* r1 = low_blur_.ptr<float>(y1);
    for (int i = 0; i < lw; ++i) base_row_[i] = keep * ((1.0f - fy) * r0[i] + fy * r1[i]);
    base_row_[lw] = base_row_[lw - 1];  // x0 + 1 stays in range when lw == 1
  };
  auto t_at = [&](const float* l, int x) {
    const int i = col_index_[x];
    const float fx = col_weight_[x];
    return l[x] - ((1.0f - fx) * base_row_[i] + fx * base_row_[i + 1]);
  };

  // 3. black and white points from a subsample of T.
  samples_.clear();
  const int stride = options_.quantile_stride;
  for (int y = 0; y < h; y += stride) {
    base_row_at(y);
    const float* l = log_.ptr<float>(y);
    for (int x = 0; x < w; x += stride) samples_.push_back(t_at(l, x));
  }
  const float headroom = static_cast<float>(options_.headroom_stops);
  const float lo = quantile(samples_, options_.black_quantile) - headroom;
  float hi = quantile(samples_, options_.white_quantile) + headroom;
  if (hi <= lo) hi = lo + 1.0f;  // a uniform scene: any scale will do
  st.black_log2 = lo;
  st.white_log2 = hi;

  // 4. map T to the output range.
  out.create(h, w, out_depth);
  const float scale = (out_depth == CV_8U ? 255.0f : 1.0f) / (hi - lo);
  const float top = out_depth == CV_8U ? 255.0f : 1.0f;
  for (int y = 0; y < h; ++y) {
    base_row_at(y);
    const float* l = log_.ptr<float>(y);
    if (out_depth == CV_8U) {
      uint8_t* o = out.ptr<uint8_t>(y);
      for (int x = 0; x < w; ++x) {
        const float v = std::clamp((t_at(l, x) - lo) * scale, 0.0f, top);
        o[x] = static_cast<uint8_t>(v + 0.5f);
      }
    } else {
      float* o = out.ptr<float>(y);
      for (int x = 0; x < w; ++x) o[x] = std::clamp((t_at(l, x) - lo) * scale, 0.0f, top);
    }
  }
  return st;
}

}  // namespace sta::preprocess
