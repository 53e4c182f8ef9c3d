#include "algorithms/preprocess/undistort.hpp"

#include "algorithms/common/cpu_dispatch.hpp"
#include "algorithms/preprocess/sensor_model.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#if STA_SIMD_X86
#include <immintrin.h>
#endif

#include <algorithm>
#include <cstdint>

namespace sta::preprocess {

namespace {

#if STA_SIMD_X86
constexpr int kTabBits = 5;  // OpenCV's INTER_BITS: 1/32 px
constexpr int kTab = 1 << kTabBits;
// Rows per parallel stripe: fine enough to balance two to sixteen threads.
constexpr int kRowsPerStripe = 32;

// One output pixel, constant border 0. OpenCV's 8-bit bilinear weights are the 1/32 px
// fractions' products scaled to 2^15; they are all multiples of 2^5, so its
// (sum + 2^14) >> 15 equals this (sum + 2^9) >> 10 with the products themselves.
inline uint8_t remap_pixel(const cv::Mat& in, int sx, int sy, int frac) {
  const int fx = frac & (kTab - 1), fy = frac >> kTabBits;
  const int w[4] = {(kTab - fx) * (kTab - fy), fx * (kTab - fy), (kTab - fx) * fy, fx * fy};
  int sum = 0;
  for (int k = 0; k < 4; ++k) {
    const int x = sx + (k & 1), y = sy + (k >> 1);
    if (x >= 0 && y >= 0 && x < in.cols && y < in.rows) sum += w[k] * in.ptr<uint8_t>(y)[x];
  }
  return static_cast<uint8_t>((sum + (1 << (2 * kTabBits - 1))) >> (2 * kTabBits));
}

// Columns [x0, x1) of output row y, each pixel on its own.
void remap_span(const cv::Mat& in, const int16_t* xy, const uint16_t* frac, int x0, int x1, uint8_t* out) {
  for (int x = x0; x < x1; ++x) out[x] = remap_pixel(in, xy[2 * x], xy[2 * x + 1], frac[x]);
}

// Columns [x0, x1) of an output row whose sources lie inside with 4 bytes to spare: eight
// pixels per step, each 32-bit gather bringing a source pixel and its right neighbour.
STA_TARGET_AVX2 void remap_inner_avx2(const cv::Mat& in, const int16_t* xy, const uint16_t* frac, int x0, int x1,
                                      uint8_t* out) {
  const auto* base = reinterpret_cast<const int*>(in.data);  // gathers take byte offsets (scale 1)
  const __m256i step = _mm256_set1_epi32(static_cast<int>(in.step[0]));
  const __m256i lo8 = _mm256_set1_epi32(0xFF), hi8 = _mm256_set1_epi32(0xFF00);
  const __m256i tab = _mm256_set1_epi32(kTab), tab_mask = _mm256_set1_epi32(kTab - 1);
  const __m256i half = _mm256_set1_epi32(1 << (2 * kTabBits - 1));
  int x = x0;
  for (; x + 8 <= x1; x += 8) {
    const __m256i p = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(xy + 2 * x));
    const __m256i sx = _mm256_srai_epi32(_mm256_slli_epi32(p, 16), 16), sy = _mm256_srai_epi32(p, 16);
    const __m256i off = _mm256_add_epi32(_mm256_mullo_epi32(sy, step), sx);
    const __m256i g0 = _mm256_i32gather_epi32(base, off, 1);
    const __m256i g1 = _mm256_i32gather_epi32(base, _mm256_add_epi32(off, step), 1);
    // (left, right) as two 16-bit halves of each 32-bit lane, for madd.
    const __m256i r0 = _mm256_or_si256(_mm256_and_si256(g0, lo8), _mm256_slli_epi32(_mm256_and_si256(g0, hi8), 8));
    const __m256i r1 = _mm256_or_si256(_mm256_and_si256(g1, lo8), _mm256_slli_epi32(_mm256_and_si256(g1, hi8), 8));
    const __m256i f = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(frac + x)));
    const __m256i fx = _mm256_and_si256(f, tab_mask), fy = _mm256_srli_epi32(f, kTabBits);
    const __m256i wx = _mm256_or_si256(_mm256_sub_epi32(tab, fx), _mm256_slli_epi32(fx, 16));  // (32 - fx, fx)
    const __m256i h0 = _mm256_madd_epi16(r0, wx), h1 = _mm256_madd_epi16(r1, wx);
    __m256i s = _mm256_add_epi32(_mm256_mullo_epi32(h0, _mm256_sub_epi32(tab, fy)), _mm256_mullo_epi32(h1, fy));
    s = _mm256_srli_epi32(_mm256_add_epi32(s, half), 2 * kTabBits);  // 0..255: no saturation needed
    const __m256i w16 = _mm256_permute4x64_epi64(_mm256_packus_epi32(s, s), 0x08);  // 8 x uint16 in the low 128 bits
    const __m128i b = _mm_packus_epi16(_mm256_castsi256_si128(w16), _mm256_castsi256_si128(w16));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(out + x), b);
  }
  remap_span(in, xy, frac, x, x1, out);
}
#endif

}  // namespace

Undistorter::Undistorter(const CameraModel& camera) : size_(camera.width, camera.height) {
  if (camera.width <= 0 || camera.height <= 0) throw PreprocessError("camera model: resolution must be > 0");
  if (!(camera.fx > 0 && camera.fy > 0)) throw PreprocessError("camera model: intrinsics fx and fy must be > 0");
  const cv::Matx33d K(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  const cv::Vec<double, 5> dist(camera.k1, camera.k2, camera.p1, camera.p2, camera.k3);
  cv::Mat map_x, map_y;
  cv::initUndistortRectifyMap(K, dist, cv::noArray(), K, size_, CV_32FC1, map_x, map_y);
  cv::convertMaps(map_x, map_y, map_xy_, map_frac_, CV_16SC2);
  inner_lo_.assign(static_cast<size_t>(size_.height), 0);
  inner_hi_.assign(static_cast<size_t>(size_.height), 0);
  for (int y = 0; y < size_.height; ++y) {
    const int16_t* xy = map_xy_.ptr<int16_t>(y);
    // The vector path reads 4 bytes from (sx, sy) and (sx, sy + 1): both rows inside, and
    // sx + 3 inside the row unless a next row follows the second one.
    auto inner = [&](int x) {
      const int sx = xy[2 * x], sy = xy[2 * x + 1];
      return sx >= 0 && sy >= 0 && sy + 1 < size_.height && (sx + 3 < size_.width || (sx + 1 < size_.width && sy + 2 < size_.height));
    };
    int lo = 0;
    while (lo < size_.width && !inner(lo)) ++lo;
    int hi = lo;
    while (hi < size_.width && inner(hi)) ++hi;
    inner_lo_[static_cast<size_t>(y)] = lo;
    inner_hi_[static_cast<size_t>(y)] = hi;  // columns after a gap, if any, take the border path
  }
}

void Undistorter::apply(const cv::Mat& in, cv::Mat& out) const {
  if (in.size() != size_)
    throw PreprocessError("undistort input is " + std::to_string(in.cols) + "x" + std::to_string(in.rows) +
                          " but the camera is " + std::to_string(size_.width) + "x" + std::to_string(size_.height));
  // Without AVX2, OpenCV's own SIMD remap (the same output, bit for bit).
  if (in.type() != CV_8UC1 || !simd::avx2_available()) {
    cv::remap(in, out, map_xy_, map_frac_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    return;
  }
#if STA_SIMD_X86
  const cv::Mat src = in.data == out.data ? in.clone() : in;  // not in place
  out.create(size_, CV_8UC1);
  cv::parallel_for_(cv::Range(0, size_.height), [&](const cv::Range& r) {
    for (int y = r.start; y < r.end; ++y) {
      const auto* xy = map_xy_.ptr<int16_t>(y);
      const auto* frac = map_frac_.ptr<uint16_t>(y);
      uint8_t* o = out.ptr<uint8_t>(y);
      const int lo = inner_lo_[static_cast<size_t>(y)], hi = inner_hi_[static_cast<size_t>(y)];
      remap_span(src, xy, frac, 0, lo, o);
      remap_inner_avx2(src, xy, frac, lo, hi, o);
      remap_span(src, xy, frac, hi, size_.width, o);
    }
  }, std::max(1, size_.height / kRowsPerStripe));
#endif
}

}  // namespace sta::preprocess
