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

  // 1. log radiance (natural log inside; the options are in stops = log2 units).
  cv::max(radiance, floor, log_);
  cv::log(log_, log_);
  constexpr double kLn2 = 0.69314718055994531;

  // 2. base at low resolution.
  const int b = options_.base_block_px;
  const int lw = std::max(1, (w + b - 1) / b), lh = std::max(1, (h + b - 1) / b);
  cv::resize(log_, low_, cv::Size(lw, lh), 0, 0, cv::INTER_AREA);
  // Edge-aware at low resolution: a shadow boundary (many stops) stays a step in the base
  // instead of leaking a ramp tens of pixels into the regions on either side, where a ramp
  // would tilt the edges of bolts near it.
  const double sigma_low = options_.base_sigma_px / b;
  cv::bilateralFilter(low_, low_blur_, -1, options_.base_edge_stops * kLn2, sigma_low, cv::BORDER_REPLICATE);

  TonemapStats st;
  samples_.assign(low_blur_.begin<float>(), low_blur_.end<float>());
  const double base_range = (quantile(samples_, 0.99) - quantile(samples_, 0.01)) / kLn2;
  st.base_compression = base_range > options_.base_range_stops ? options_.base_range_stops / base_range : 1.0;
  const float keep = static_cast<float>(1.0 - st.base_compression);  // share of B removed

  // Bilinear upsampling (pixel centres aligned, as cv::resize INTER_LINEAR): columns are
  // grouped by their left low-resolution neighbour so the inner loops are contiguous.
  const double sx = static_cast<double>(w) / lw, sy = static_cast<double>(h) / lh;
  col_weight_.resize(w);
  col_start_.assign(static_cast<size_t>(lw) + 1, w);
  for (int x = w - 1; x >= 0; --x) {
    const double lx = std::clamp((x + 0.5) / sx - 0.5, 0.0, lw - 1.0);
    const int x0 = std::min(static_cast<int>(lx), std::max(lw - 2, 0));
    col_start_[x0] = x;
    col_weight_[x] = lw > 1 ? static_cast<float>(lx - x0) : 0.0f;
  }
  for (int i = lw - 1; i >= 0; --i) col_start_[i] = std::min(col_start_[i], col_start_[i + 1]);
  base_low_row_.resize(static_cast<size_t>(lw) + 1);
  base_row_.resize(w);
  t_row_.resize(w);
  // T = log - keep * base for row y, into t_row_.
  auto t_row_at = [&](int y) {
    const double ly = std::clamp((y + 0.5) / sy - 0.5, 0.0, lh - 1.0);
    const int y0 = std::min(static_cast<int>(ly), std::max(lh - 2, 0));
    const int y1 = std::min(y0 + 1, lh - 1);
    const float fy = static_cast<float>(ly - y0);
    const float* r0 = low_blur_.ptr<float>(y0);
    const float* r1 = low_blur_.ptr<float>(y1);
    float* bl = base_low_row_.data();
    for (int i = 0; i < lw; ++i) bl[i] = keep * ((1.0f - fy) * r0[i] + fy * r1[i]);
    bl[lw] = bl[lw - 1];  // x0 + 1 stays in range when lw == 1
    float* base = base_row_.data();
    const float* cw = col_weight_.data();
    for (int i = 0; i < lw; ++i) {
      const float a = bl[i], d = bl[i + 1] - bl[i];
      for (int x = col_start_[i]; x < col_start_[i + 1]; ++x) base[x] = a + d * cw[x];
    }
    const float* l = log_.ptr<float>(y);
    float* t = t_row_.data();
    for (int x = 0; x < w; ++x) t[x] = l[x] - base[x];
  };

  // 3. black and white points from a subsample of T.
  samples_.clear();
  const int stride = options_.quantile_stride;
  for (int y = 0; y < h; y += stride) {
    t_row_at(y);
    for (int x = 0; x < w; x += stride) samples_.push_back(t_row_[x]);
  }
  const float headroom = static_cast<float>(options_.headroom_stops * kLn2);
  const float lo = quantile(samples_, options_.black_quantile) - headroom;
  float hi = quantile(samples_, options_.white_quantile) + headroom;
  if (hi <= lo) hi = lo + 1.0f;  // a uniform scene: any scale will do
  st.black_log2 = lo / kLn2;
  st.white_log2 = hi / kLn2;

  // 4. map T to the output range.
  out.create(h, w, out_depth);
  const double top = out_depth == CV_8U ? 255.0 : 1.0;
  const double scale = top / (hi - lo);
  for (int y = 0; y < h; ++y) {
    t_row_at(y);
    const cv::Mat t(1, w, CV_32F, t_row_.data());
    if (out_depth == CV_8U) {
      t.convertTo(out.row(y), CV_8U, scale, -lo * scale);  // rounds and saturates to 0..255
    } else {
      float* o = out.ptr<float>(y);
      const float fs = static_cast<float>(scale), flo = lo;
      for (int x = 0; x < w; ++x) o[x] = std::min(std::max((t_row_[x] - flo) * fs, 0.0f), 1.0f);
    }
  }
  return st;
}

}  // namespace sta::preprocess
