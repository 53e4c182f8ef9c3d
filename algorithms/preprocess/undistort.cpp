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

// One block of 8 outputs from its source window (top-left pixel p0, row step `step`): the
// codes' x offsets become byte shuffles that pick each pixel's (left, right) source pair
// from the window's rows into the two 16-bit halves of its 32-bit lane; then OpenCV's
// weights: (left (32 - fx) + right fx) per row by madd, the two rows by madd with
// (32 - fy, fy), rounded. `rows`: some pixels read the next row pair (code bit 4).
STA_TARGET_AVX2 inline __m256i window_row_avx2(const uint8_t* p, __m256i pick) {
  return _mm256_shuffle_epi8(_mm256_broadcastsi128_si256(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p))), pick);
}
STA_TARGET_AVX2 inline void remap_window_avx2(const uint8_t* p0, size_t step, const uint16_t* code, bool rows,
                                              uint8_t* out) {
  const __m256i c = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(code)));
  const __m256i dx = _mm256_and_si256(c, _mm256_set1_epi32(15));
  // Bytes (dx, zero, dx + 1, zero) per lane: a shuffle index with the top bit set gives 0.
  const __m256i pick = _mm256_add_epi32(_mm256_or_si256(dx, _mm256_slli_epi32(dx, 16)),
                                        _mm256_set1_epi32(static_cast<int>(0x80018000u)));
  __m256i top = window_row_avx2(p0, pick), bottom = window_row_avx2(p0 + step, pick);
  if (rows) {
    const __m256i next = _mm256_cmpeq_epi32(_mm256_and_si256(c, _mm256_set1_epi32(16)), _mm256_set1_epi32(16));
    top = _mm256_blendv_epi8(top, bottom, next);
    bottom = _mm256_blendv_epi8(bottom, window_row_avx2(p0 + 2 * step, pick), next);
  }
  const __m256i tab = _mm256_set1_epi32(kTab), mask = _mm256_set1_epi32(kTab - 1);
  const __m256i fx = _mm256_and_si256(_mm256_srli_epi32(c, 5), mask);
  const __m256i fy = _mm256_and_si256(_mm256_srli_epi32(c, 5 + kTabBits), mask);
  const __m256i wx = _mm256_or_si256(_mm256_sub_epi32(tab, fx), _mm256_slli_epi32(fx, 16));  // (32 - fx, fx)
  const __m256i wy = _mm256_or_si256(_mm256_sub_epi32(tab, fy), _mm256_slli_epi32(fy, 16));  // (32 - fy, fy)
  // Each row's sum is at most 255 * 32: the two fit the 16-bit halves of a lane.
  const __m256i h = _mm256_or_si256(_mm256_madd_epi16(top, wx), _mm256_slli_epi32(_mm256_madd_epi16(bottom, wx), 16));
  __m256i sum = _mm256_madd_epi16(h, wy);
  sum = _mm256_srli_epi32(_mm256_add_epi32(sum, _mm256_set1_epi32(1 << (2 * kTabBits - 1))), 2 * kTabBits);
  const __m256i w16 = _mm256_permute4x64_epi64(_mm256_packus_epi32(sum, sum), 0x08);  // 8 x uint16 in the low 128 bits
  const __m128i b = _mm_packus_epi16(_mm256_castsi256_si128(w16), _mm256_castsi256_si128(w16));
  _mm_storel_epi64(reinterpret_cast<__m128i*>(out), b);
}

// Two neighbouring window blocks, 16 outputs, in 16-bit lanes: block A in the low 128 bits,
// block B in the high 128 bits (byte shuffles stay within a 128-bit half, so each picks from
// its own window). Per pixel the shuffle puts its (left, right) bytes side by side and one
// maddubs gives the row's sum H = left (32 - fx) + right fx (at most 255 * 32: 16 bits).
// OpenCV's (32 - fy) Ht + fy Hb = 32 Ht + fy (Hb - Ht) does not fit 16 bits, but its
// rounding does: (32 Ht + X + 2^9) >> 10 == (Ht + floor(X / 32) + 16) >> 5 for integer X
// (32 Ht is a multiple of 32), and floor(fy (Hb - Ht) / 32) is mulhi(2 (Hb - Ht), fy << 10)
// (|2 (Hb - Ht)| <= 16320, fy << 10 <= 31744). So the same bits as remap_window_avx2 and
// cv::remap, in about half its operations per output. `rows`: some pixel of A or B reads the
// next row pair; a3 / b3 is then the third row (a block without that bit passes any row it
// may read: its pixels never select it).
STA_TARGET_AVX2 inline __m256i window_pair_row_avx2(const uint8_t* a, const uint8_t* b) {
  return _mm256_inserti128_si256(_mm256_castsi128_si256(_mm_loadu_si128(reinterpret_cast<const __m128i*>(a))),
                                 _mm_loadu_si128(reinterpret_cast<const __m128i*>(b)), 1);
}
STA_TARGET_AVX2 inline void remap_window_pair_avx2(const uint8_t* pa, const uint8_t* pb, size_t step, const uint16_t* code,
                                                   bool rows, const uint8_t* a3, const uint8_t* b3, uint8_t* out) {
  const __m256i c = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(code));
  const __m256i dx = _mm256_and_si256(c, _mm256_set1_epi16(15));
  const __m256i pick = _mm256_add_epi16(_mm256_or_si256(dx, _mm256_slli_epi16(dx, 8)), _mm256_set1_epi16(0x0100));
  const __m256i fx = _mm256_and_si256(_mm256_srli_epi16(c, 5), _mm256_set1_epi16(kTab - 1));
  const __m256i wx = _mm256_or_si256(_mm256_sub_epi16(_mm256_set1_epi16(kTab), fx), _mm256_slli_epi16(fx, 8));
  const __m256i fy10 = _mm256_and_si256(c, _mm256_set1_epi16(static_cast<int16_t>((kTab - 1) << (5 + kTabBits))));
  __m256i top = _mm256_shuffle_epi8(window_pair_row_avx2(pa, pb), pick);
  __m256i bottom = _mm256_shuffle_epi8(window_pair_row_avx2(pa + step, pb + step), pick);
  if (rows) {
    const __m256i next = _mm256_cmpeq_epi16(_mm256_and_si256(c, _mm256_set1_epi16(16)), _mm256_set1_epi16(16));
    const __m256i third = _mm256_shuffle_epi8(window_pair_row_avx2(a3, b3), pick);
    top = _mm256_blendv_epi8(top, bottom, next);
    bottom = _mm256_blendv_epi8(bottom, third, next);
  }
  const __m256i ht = _mm256_maddubs_epi16(top, wx), hb = _mm256_maddubs_epi16(bottom, wx);
  const __m256i q = _mm256_mulhi_epi16(_mm256_slli_epi16(_mm256_sub_epi16(hb, ht), 1), fy10);
  const __m256i v = _mm256_srli_epi16(_mm256_add_epi16(_mm256_add_epi16(ht, q), _mm256_set1_epi16(16)), 5);
  const __m128i bytes = _mm_packus_epi16(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(out), bytes);
}

// One block by its kind (the blocks that do not pair up). Not inlined: it keeps the pair
// loop's registers free.
STA_TARGET_AVX2 __attribute__((noinline)) void remap_block_avx2(const cv::Mat& src, const Undistorter::Block& b,
                                                                const uint16_t* code, const int16_t* xy,
                                                                const uint16_t* frac, uint8_t* o, int x0) {
  using Kind = Undistorter::Kind;
  switch (b.kind) {
    case Kind::kWindow:
    case Kind::kWindowRows:
      remap_window_avx2(src.ptr<uint8_t>(b.sy0) + b.sx0, src.step[0], code, b.kind == Kind::kWindowRows, o + x0);
      break;
    case Kind::kBorder:
      for (int i = 0; i < 8; ++i)
        o[x0 + i] = remap_pixel(src, b.sx0 + (code[i] & 15), b.sy0 + ((code[i] >> 4) & 1), code[i] >> 5);
      break;
    case Kind::kRaw:
      for (int x = x0; x < std::min(x0 + 8, src.cols); ++x) o[x] = remap_pixel(src, xy[2 * x], xy[2 * x + 1], frac[x]);
      break;
  }
}

// One output row of the compact table: pairs of neighbouring window blocks by
// remap_window_pair_avx2 (the pair table gives both windows' offsets in a continuous image
// and whether either reads the next row pair), the other blocks one by one.
STA_TARGET_AVX2 inline void remap_row_avx2(const cv::Mat& src, const Undistorter::Block* blocks, const uint16_t* codes,
                                           const Undistorter::Pair* pairs, int blocks_per_row, const int16_t* xy,
                                           const uint16_t* frac, uint8_t* o) {
  using Pair = Undistorter::Pair;
  const size_t step = src.step[0];
  const uint8_t* base = src.data;
  const int n_pairs = blocks_per_row / 2;
  // The pairs first, the other blocks in a second loop: a call inside the pair loop would make
  // GCC rebuild the vector constants after it in every step.
  bool singles = false;
  for (int i = 0; i < n_pairs; ++i) {
    const Pair p = pairs[i];
    if ((p.a & Pair::kSingle) != 0) {
      singles = true;
      continue;
    }
    const uint8_t* pa = base + (p.a & Pair::kOffset);
    const uint8_t* pb = base + p.b;
    const bool rows = (p.a & (Pair::kRowsA | Pair::kRowsB)) != 0;
    remap_window_pair_avx2(pa, pb, step, codes + 16 * i, rows, pa + ((p.a & Pair::kRowsA) ? 2 : 1) * step,
                           pb + ((p.a & Pair::kRowsB) ? 2 : 1) * step, o + 16 * i);
  }
  for (int i = 0; singles && i < n_pairs; ++i)
    if ((pairs[i].a & Pair::kSingle) != 0) {
      remap_block_avx2(src, blocks[2 * i], codes + 16 * i, xy, frac, o, 16 * i);
      remap_block_avx2(src, blocks[2 * i + 1], codes + 16 * i + 8, xy, frac, o, 16 * i + 8);
    }
  if (blocks_per_row % 2 != 0)
    remap_block_avx2(src, blocks[blocks_per_row - 1], codes + 8 * (blocks_per_row - 1), xy, frac, o, 8 * (blocks_per_row - 1));
}

// AVX-512 (BW): two neighbouring pairs, 32 outputs, per 512-bit step: the four blocks'
// windows in the four 128-bit quarters and the same 16-bit lane arithmetic as
// remap_window_pair_avx2 (so the same bits as cv::remap); a pair next to a single one goes
// through the AVX2 pair step, the single blocks through remap_block_avx2.
STA_TARGET_AVX512 inline __m512i window_quad_row_avx512(const uint8_t* a, const uint8_t* b, const uint8_t* c,
                                                        const uint8_t* d) {
  const auto q = [](const uint8_t* p) { return _mm_loadu_si128(reinterpret_cast<const __m128i*>(p)); };
  __m512i w = _mm512_castsi128_si512(q(a));
  w = _mm512_inserti32x4(w, q(b), 1);
  w = _mm512_inserti32x4(w, q(c), 2);
  return _mm512_inserti32x4(w, q(d), 3);
}
STA_TARGET_AVX512 inline void remap_window_quad_avx512(const uint8_t* const* p, const uint8_t* const* p3, size_t step,
                                                       const uint16_t* code, bool rows, uint8_t* out) {
  const __m512i c = _mm512_loadu_si512(code);
  const __m512i dx = _mm512_and_si512(c, _mm512_set1_epi16(15));
  const __m512i pick = _mm512_add_epi16(_mm512_or_si512(dx, _mm512_slli_epi16(dx, 8)), _mm512_set1_epi16(0x0100));
  const __m512i fx = _mm512_and_si512(_mm512_srli_epi16(c, 5), _mm512_set1_epi16(kTab - 1));
  const __m512i wx = _mm512_or_si512(_mm512_sub_epi16(_mm512_set1_epi16(kTab), fx), _mm512_slli_epi16(fx, 8));
  const __m512i fy10 = _mm512_and_si512(c, _mm512_set1_epi16(static_cast<int16_t>((kTab - 1) << (5 + kTabBits))));
  __m512i top = _mm512_shuffle_epi8(window_quad_row_avx512(p[0], p[1], p[2], p[3]), pick);
  __m512i bottom =
      _mm512_shuffle_epi8(window_quad_row_avx512(p[0] + step, p[1] + step, p[2] + step, p[3] + step), pick);
  if (rows) {
    const __mmask32 next = _mm512_test_epi16_mask(c, _mm512_set1_epi16(16));
    const __m512i third = _mm512_shuffle_epi8(window_quad_row_avx512(p3[0], p3[1], p3[2], p3[3]), pick);
    top = _mm512_mask_mov_epi16(top, next, bottom);
    bottom = _mm512_mask_mov_epi16(bottom, next, third);
  }
  const __m512i ht = _mm512_maddubs_epi16(top, wx), hb = _mm512_maddubs_epi16(bottom, wx);
  const __m512i q = _mm512_mulhi_epi16(_mm512_slli_epi16(_mm512_sub_epi16(hb, ht), 1), fy10);
  const __m512i v = _mm512_srli_epi16(_mm512_add_epi16(_mm512_add_epi16(ht, q), _mm512_set1_epi16(16)), 5);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(out), _mm512_cvtepi16_epi8(v));  // each level is 0..255
}
STA_TARGET_AVX512 void remap_row_avx512(const cv::Mat& src, const Undistorter::Block* blocks, const uint16_t* codes,
                                        const Undistorter::Pair* pairs, int blocks_per_row, const int16_t* xy,
                                        const uint16_t* frac, uint8_t* o) {
  using Pair = Undistorter::Pair;
  const size_t step = src.step[0];
  const uint8_t* base = src.data;
  const int n_pairs = blocks_per_row / 2;
  const auto windows = [&](const Pair& pr, const uint8_t** p, const uint8_t** p3) {
    p[0] = base + (pr.a & Pair::kOffset);
    p[1] = base + pr.b;
    p3[0] = p[0] + ((pr.a & Pair::kRowsA) ? 2 : 1) * step;
    p3[1] = p[1] + ((pr.a & Pair::kRowsB) ? 2 : 1) * step;
  };
  bool singles = false;
  int i = 0;
  for (; i + 1 < n_pairs; i += 2) {
    const Pair p0 = pairs[i], p1 = pairs[i + 1];
    const uint8_t* p[4];
    const uint8_t* p3[4];
    if (((p0.a | p1.a) & Pair::kSingle) == 0) {
      windows(p0, p, p3);
      windows(p1, p + 2, p3 + 2);
      remap_window_quad_avx512(p, p3, step, codes + 16 * i, ((p0.a | p1.a) & (Pair::kRowsA | Pair::kRowsB)) != 0,
                               o + 16 * i);
      continue;
    }
    singles = true;
    for (const int k : {i, i + 1})
      if ((pairs[k].a & Pair::kSingle) == 0) {
        windows(pairs[k], p, p3);
        remap_window_pair_avx2(p[0], p[1], step, codes + 16 * k, (pairs[k].a & (Pair::kRowsA | Pair::kRowsB)) != 0, p3[0],
                               p3[1], o + 16 * k);
      }
  }
  for (; i < n_pairs; ++i) {  // an odd pair out
    if ((pairs[i].a & Pair::kSingle) != 0) {
      singles = true;
      continue;
    }
    const uint8_t* p[2];
    const uint8_t* p3[2];
    windows(pairs[i], p, p3);
    remap_window_pair_avx2(p[0], p[1], step, codes + 16 * i, (pairs[i].a & (Pair::kRowsA | Pair::kRowsB)) != 0, p3[0],
                           p3[1], o + 16 * i);
  }
  for (i = 0; singles && i < n_pairs; ++i)
    if ((pairs[i].a & Pair::kSingle) != 0) {
      remap_block_avx2(src, blocks[2 * i], codes + 16 * i, xy, frac, o, 16 * i);
      remap_block_avx2(src, blocks[2 * i + 1], codes + 16 * i + 8, xy, frac, o, 16 * i + 8);
    }
  if (blocks_per_row % 2 != 0)
    remap_block_avx2(src, blocks[blocks_per_row - 1], codes + 8 * (blocks_per_row - 1), xy, frac, o, 8 * (blocks_per_row - 1));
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
  // The compact table (undistort.hpp): blocks of 8 outputs whose sources span at most 15
  // columns and two adjacent rows fit one 16-byte window per row pair.
  const int w = size_.width, h = size_.height;
  blocks_per_row_ = (w + 7) / 8;
  blocks_.assign(static_cast<size_t>(blocks_per_row_) * static_cast<size_t>(h), Block{});
  codes_.assign(blocks_.size() * 8, 0);
  for (int y = 0; y < h; ++y) {
    const int16_t* xy = map_xy_.ptr<int16_t>(y);
    const uint16_t* frac = map_frac_.ptr<uint16_t>(y);
    for (int bx = 0; bx < blocks_per_row_; ++bx) {
      const size_t index = static_cast<size_t>(y) * static_cast<size_t>(blocks_per_row_) + static_cast<size_t>(bx);
      Block& b = blocks_[index];
      const int x0 = 8 * bx;
      if (x0 + 8 > w) continue;  // a partial block at the right edge: raw
      int sx_min = xy[2 * x0], sx_max = sx_min, sy_min = xy[2 * x0 + 1], sy_max = sy_min;
      for (int x = x0 + 1; x < x0 + 8; ++x) {
        sx_min = std::min<int>(sx_min, xy[2 * x]);
        sx_max = std::max<int>(sx_max, xy[2 * x]);
        sy_min = std::min<int>(sy_min, xy[2 * x + 1]);
        sy_max = std::max<int>(sy_max, xy[2 * x + 1]);
      }
      if (sx_max - sx_min > 14 || sy_max - sy_min > 1) continue;  // the window does not hold them: raw
      for (int i = 0; i < 8; ++i) {
        const int x = x0 + i;
        codes_[8 * index + static_cast<size_t>(i)] =
            static_cast<uint16_t>((xy[2 * x] - sx_min) | ((xy[2 * x + 1] - sy_min) << 4) | (frac[x] << 5));
      }
      const bool rows = sy_max > sy_min;
      // The vector path reads 16 bytes of rows sy_min .. sy_min + 1 (+ 1 with `rows`).
      const bool inside = sx_min >= 0 && sx_min + 16 <= w && sy_min >= 0 && sy_min + 1 + (rows ? 1 : 0) < h;
      b.sx0 = static_cast<int16_t>(sx_min);
      b.sy0 = static_cast<int16_t>(sy_min);
      b.kind = !inside ? Kind::kBorder : rows ? Kind::kWindowRows : Kind::kWindow;
    }
  }
  // The pair table: window offsets in a continuous image (flags above them), or kSingle.
  const int n_pairs = blocks_per_row_ / 2;
  pairs_.assign(static_cast<size_t>(n_pairs) * static_cast<size_t>(h), Pair{Pair::kSingle, 0});
  const bool offsets_fit = static_cast<int64_t>(w) * h <= static_cast<int64_t>(Pair::kOffset);
  for (int y = 0; y < h && offsets_fit; ++y)
    for (int i = 0; i < n_pairs; ++i) {
      const size_t index = static_cast<size_t>(y) * static_cast<size_t>(blocks_per_row_) + 2 * static_cast<size_t>(i);
      const Block& a = blocks_[index];
      const Block& b = blocks_[index + 1];
      const auto window = [](Kind k) { return k == Kind::kWindow || k == Kind::kWindowRows; };
      if (!window(a.kind) || !window(b.kind)) continue;
      Pair& p = pairs_[static_cast<size_t>(y) * static_cast<size_t>(n_pairs) + static_cast<size_t>(i)];
      p.a = static_cast<uint32_t>(a.sy0 * w + a.sx0) | (a.kind == Kind::kWindowRows ? Pair::kRowsA : 0u) |
            (b.kind == Kind::kWindowRows ? Pair::kRowsB : 0u);
      p.b = static_cast<uint32_t>(b.sy0 * w + b.sx0);
    }
}

Undistorter::BlockCounts Undistorter::block_counts() const {
  BlockCounts c;
  for (const Block& b : blocks_) {
    c.window += b.kind == Kind::kWindow;
    c.window_rows += b.kind == Kind::kWindowRows;
    c.border += b.kind == Kind::kBorder;
    c.raw += b.kind == Kind::kRaw;
  }
  return c;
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
  // Not in place, and continuous (the pair table's offsets assume rows of size_.width bytes).
  const cv::Mat src = in.data == out.data || !in.isContinuous() ? in.clone() : in;
  out.create(size_, CV_8UC1);
  const bool avx512 = simd::best_isa() == simd::Isa::kAvx512;
  cv::parallel_for_(cv::Range(0, size_.height), [&](const cv::Range& r) {
    for (int y = r.start; y < r.end; ++y) {
      const auto* xy = map_xy_.ptr<int16_t>(y);
      const auto* frac = map_frac_.ptr<uint16_t>(y);
      uint8_t* o = out.ptr<uint8_t>(y);
      const size_t row0 = static_cast<size_t>(y) * static_cast<size_t>(blocks_per_row_);
      const Pair* pairs = pairs_.data() + static_cast<size_t>(y) * static_cast<size_t>(blocks_per_row_ / 2);
      if (avx512)
        remap_row_avx512(src, blocks_.data() + row0, codes_.data() + 8 * row0, pairs, blocks_per_row_, xy, frac, o);
      else
        remap_row_avx2(src, blocks_.data() + row0, codes_.data() + 8 * row0, pairs, blocks_per_row_, xy, frac, o);
    }
  }, std::max(1, size_.height / kRowsPerStripe));
#endif
}

}  // namespace sta::preprocess
