#include "simulators/render/sensor.hpp"

#include "algorithms/common/parallel.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <stdexcept>

namespace sta::render {

namespace {

uint64_t splitmix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// Below this many electrons shot noise is drawn exactly from the Poisson law.
constexpr double kExactPoissonBelow = 64.0;

double unit(uint64_t h) { return (static_cast<double>(h >> 11) + 0.5) / 9007199254740992.0; }  // (0, 1)

double percentile(std::vector<float>& v, double q) {
  if (v.empty()) return 0.0;
  const auto k = static_cast<size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace

uint64_t mix_seed(uint64_t a, uint64_t b) { return splitmix(splitmix(a) ^ (b + 0x632BE59BD9B4E019ULL)); }

double saturation_electrons(const CameraModel& cam) {
  return std::min(cam.full_well_e, (cam.max_dn() - cam.black_level_dn) * cam.gain_e_per_dn);
}

cv::Mat prnu_gain(const CameraModel& cam, uint64_t camera_seed, cv::Rect roi) {
  cv::Mat g(roi.size(), CV_32F);
  for (int y = 0; y < roi.height; ++y) {
    float* p = g.ptr<float>(y);
    for (int x = 0; x < roi.width; ++x) {
      const uint64_t h = mix_seed(camera_seed, (static_cast<uint64_t>(roi.y + y) << 32) | static_cast<uint64_t>(roi.x + x));
      // Box-Muller on two hashed uniforms.
      const double n = std::sqrt(-2.0 * std::log(unit(h))) * std::cos(2 * std::numbers::pi * unit(splitmix(h)));
      p[x] = static_cast<float>(1.0 + cam.prnu_rms * n);
    }
  }
  return g;
}

cv::Mat expose(const cv::Mat& e_per_s, cv::Point origin, const CameraModel& cam, double exposure_us,
               uint64_t noise_seed, const ExposeOptions& opt, const cv::Mat& prnu) {
  if (e_per_s.type() != CV_32F) throw std::invalid_argument("expose: irradiance must be CV_32F");
  if (!(exposure_us > 0)) throw std::invalid_argument("expose: exposure must be > 0 us");
  if (!(opt.gain > 0)) throw std::invalid_argument("expose: gain must be > 0");
  cv::Mat gain_map = prnu;
  if (opt.prnu && gain_map.empty()) gain_map = prnu_gain(cam, opt.camera_seed, {origin, e_per_s.size()});
  if (opt.prnu && gain_map.size() != e_per_s.size()) throw std::invalid_argument("expose: PRNU map size differs");
  const double t = exposure_us * 1e-6;
  const double e_per_dn = cam.gain_e_per_dn / opt.gain;
  const double max_dn = cam.max_dn();
  cv::Mat out(e_per_s.size(), CV_16U);
  parallel_for(e_per_s.rows, opt.threads, [&](int y) {
    std::mt19937_64 rng(mix_seed(noise_seed, static_cast<uint64_t>(origin.y + y)));
    std::normal_distribution<double> gauss(0.0, 1.0);
    const float* irr = e_per_s.ptr<float>(y);
    const float* g = opt.prnu ? gain_map.ptr<float>(y) : nullptr;
    uint16_t* o = out.ptr<uint16_t>(y);
    for (int x = 0; x < e_per_s.cols; ++x) {
      const double mean = (irr[x] * (g ? g[x] : 1.0f) + cam.dark_current_e_per_s) * t;
      double e = mean;
      if (opt.noise) {
        if (mean < kExactPoissonBelow) {
          // Exact Poisson by inversion (O(mean) steps, cheap at these counts), then read noise.
          const double u = unit(rng());
          double p = std::exp(-mean), cdf = p;
          int k = 0;
          while (u > cdf && k < 4 * static_cast<int>(kExactPoissonBelow)) {
            ++k;
            p *= mean / k;
            cdf += p;
          }
          e = k + cam.read_noise_e * gauss(rng);
        } else {
          // Shot and read noise in one Gaussian: mean and variance exact, skewness off by
          // at most 1/sqrt(64) relative; the DN clip (10458 e) comes before the full well.
          e = mean + std::sqrt(mean + cam.read_noise_e * cam.read_noise_e) * gauss(rng);
        }
      }
      e = std::min(std::max(e, -4.0 * cam.read_noise_e), cam.full_well_e);
      const double dn = std::floor(cam.black_level_dn + e / e_per_dn + 0.5);
      o[x] = static_cast<uint16_t>(std::clamp(dn, 0.0, max_dn));
    }
  });
  return out;
}

BracketPlan auto_bracket(const cv::Mat& e_per_s, const CameraModel& cam, double clip_fraction,
                         double shadow_percentile, double shadow_electrons, int max_frames) {
  std::vector<float> lit;
  lit.reserve(e_per_s.total());
  for (int y = 0; y < e_per_s.rows; ++y) {
    const float* p = e_per_s.ptr<float>(y);
    for (int x = 0; x < e_per_s.cols; ++x)
      if (p[x] > 0) lit.push_back(p[x]);
  }
  if (lit.empty()) throw std::invalid_argument("auto exposure: the view holds no lit pixel");
  const double hi = percentile(lit, 1.0 - clip_fraction);
  const double lo = std::max(1e-9, percentile(lit, shadow_percentile));
  BracketPlan plan;
  // 0.9: headroom for shot noise and PRNU on the 99.9th-percentile pixel.
  plan.t_highlight_us = 0.9 * saturation_electrons(cam) / (hi + cam.dark_current_e_per_s) * 1e6;
  plan.t_shadow_us = shadow_electrons / lo * 1e6;
  double t = std::clamp(plan.t_highlight_us, cam.exposure_min_us, cam.exposure_max_us);
  plan.hit_limit = t != plan.t_highlight_us;
  plan.exposures_us.push_back(t);
  while (t < plan.t_shadow_us && static_cast<int>(plan.exposures_us.size()) < max_frames) {
    if (t * 4 > cam.exposure_max_us) {
      plan.hit_limit = true;
      break;
    }
    t *= 4;
    plan.exposures_us.push_back(t);
  }
  return plan;
}

}  // namespace sta::render
