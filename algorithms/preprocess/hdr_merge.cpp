#include "algorithms/preprocess/hdr_merge.hpp"

#include "algorithms/common/cpu_dispatch.hpp"
#include "algorithms/common/stream_store.hpp"
#include "algorithms/preprocess/log_base.hpp"

#include <opencv2/core/utility.hpp>

#if STA_SIMD_X86
#include <immintrin.h>
#endif

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>
#include <string>

namespace sta::preprocess {

using simd::Isa;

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

namespace {

// Per-frame constants, in the order of increasing exposure.
struct FrameConst {
  const cv::Mat* image;
  float offset;      // DN: black + dark current
  float t;           // us
  float e_per_us;    // sigma gain / t: signal DN -> electrons per microsecond, times sigma (merge())
  float c;           // sigma var0 / t: the signal-independent variance (read + quantisation + dark
                     // shot noise, e^2) per microsecond of exposure, times sigma
  float pred_limit;  // signal DN of the previous frame above which this frame is not used
  float sat_dn;      // raw DN at or above which the frame itself is clipped
};

struct MergeConst {
  const FrameConst* fc;
  int n;
  float e_per_s_per_dn;  // gain * 1e6: the weighted mean (DN per us) -> e-/s
  float dark_limit_dn, sat_lower_bound;
  bool fixed;  // MergeOptions::fixed_count_loops
};

// Pixels per chunk of a row: the chunk's work buffers (5 + n floats per pixel) stay in L1.
constexpr int kChunk = 256;
// Rows per parallel stripe: fine enough to balance two to sixteen threads.
constexpr int kRowsPerStripe = 32;

struct RowCounts {
  int saturated = 0, dark = 0;
};

// The inverse-variance weighted mean with the shared estimate R^ (e-/us), without a division
// per frame. var_k = R^ t_k + var0_k (e^2), w_k = t_k^2 / var_k and R_k = g s_k / t_k, so
// sum w_k R_k = g sum s_k / e_k and sum w_k = sum t_k / e_k with e_k = R^ + var0_k / t_k.
// Over a group of up to kGroup consecutive frames, with pi_k the product of the group's
// other e_j and E the product of all of them: n = sum u_k s_k pi_k = E sum u_k s_k / e_k,
// d = sum u_k t_k pi_k = E sum u_k t_k / e_k (u_k: frame k used). A bracket of one group
// (up to 4 frames) needs no division before q = n / d; more groups divide once per group
// (n / E, d / E). Every e_k is scaled by sigma, a power of two chosen per bracket so that the
// products stay far from float's limits (merge()); the ratios do not change. Every path (the
// general and fixed-count loops here, the vector kernels) forms these sums in this order.
constexpr int kGroup = 4;
struct GroupSums {
  float n, d, e;
};
template <int G>
STA_SIMD_INLINE GroupSums group_sums(const float* e, const bool* u, const float* s, const float* t) {
  float pi[G];
  GroupSums gs;
  if constexpr (G == 1) {
    pi[0] = 1.0f;
    gs.e = e[0];
  } else if constexpr (G == 2) {
    pi[0] = e[1];
    pi[1] = e[0];
    gs.e = e[0] * e[1];
  } else if constexpr (G == 3) {
    const float p01 = e[0] * e[1];
    pi[0] = e[1] * e[2];
    pi[1] = e[0] * e[2];
    pi[2] = p01;
    gs.e = p01 * e[2];
  } else {
    static_assert(G == kGroup);
    const float p01 = e[0] * e[1], p23 = e[2] * e[3];
    pi[0] = e[1] * p23;
    pi[1] = e[0] * p23;
    pi[2] = p01 * e[3];
    pi[3] = p01 * e[2];
    gs.e = p01 * p23;
  }
  float m = u[0] ? pi[0] : 0.0f;
  gs.n = m * s[0];
  gs.d = m * t[0];
  for (int k = 1; k < G; ++k) {
    m = u[k] ? pi[k] : 0.0f;
    gs.n += m * s[k];
    gs.d += m * t[k];
  }
  return gs;
}
// Adds a group's sums to the bracket's (the first group sets them).
STA_SIMD_INLINE void add_group(bool single, bool first, const GroupSums& gs, float& num, float& den) {
  if (single) {
    num = gs.n;
    den = gs.d;
    return;
  }
  const float inv = 1.0f / gs.e;
  num = first ? gs.n * inv : num + gs.n * inv;
  den = first ? gs.d * inv : den + gs.d * inv;
}
// The sums of a bracket of N frames at one pixel (the fixed-count loops), group by group.
template <int N, int K = 0>
STA_SIMD_INLINE void weighted_sums(const FrameConst* fc, float rhat, const bool* used, const float* s, float& num,
                                   float& den) {
  constexpr int G = N - K < kGroup ? N - K : kGroup;
  float e[G], t[G];
  for (int j = 0; j < G; ++j) {
    e[j] = rhat + fc[K + j].c;
    t[j] = fc[K + j].t;
  }
  add_group(N <= kGroup, K == 0, group_sums<G>(e, used + K, s + K, t), num, den);
  if constexpr (K + G < N) weighted_sums<N, K + G>(fc, rhat, used, s, num, den);
}

// The merged radiance (e-/s) from the sums, or the saturation lower bound where no frame was
// used (den is then exactly 0).
STA_SIMD_INLINE float radiance_of(float num, float den, float e_per_s_per_dn, float sat_lower_bound) {
  return den > 0.0f ? std::max(num / std::max(den, 1e-30f), 0.0f) * e_per_s_per_dn : sat_lower_bound;
}

// Group [k0, k0 + G) of merge_chunk's pass 2 over a chunk (work buffers as merge_chunk's).
template <int G>
STA_SIMD_INLINE void group_pass(const MergeConst& mc, int k0, const uint16_t* const* dn_rows, int len, const float* ws,
                                float* num, float* den) {
  const float* rhat = ws + kChunk;
  for (int x = 0; x < len; ++x) {
    float e[G], s[G], t[G];
    bool u[G];
    for (int j = 0; j < G; ++j) {
      const FrameConst& c = mc.fc[k0 + j];
      e[j] = rhat[x] + c.c;
      s[j] = static_cast<float>(dn_rows[k0 + j][x]) - c.offset;
      t[j] = c.t;
      u[j] = ws[static_cast<size_t>(5 + k0 + j) * kChunk + static_cast<size_t>(x)] != 0.0f;
    }
    add_group(mc.n <= kGroup, k0 == 0, group_sums<G>(e, u, s, t), num[x], den[x]);
  }
}

// Pixels [x0, x0 + len) of row y. ws holds (5 + n) * kChunk floats.
// All buffers are float; the selects are arithmetic blends with a 0/1 factor here and
// ternaries in merge_chunk_n (the same values: u * a + (1 - u) * b is exactly a or b for
// finite a, b), which vectorise as blends under -fno-trapping-math (the build's flag).
STA_SIMD_INLINE RowCounts merge_chunk(const MergeConst& mc, const uint16_t* const* dn_rows, int len, const float* inv_resp,
                                      float* out, uint8_t* fl, float* ws) {
  float* prev = ws;
  float* rhat = ws + kChunk;
  float* best = ws + 2 * kChunk;
  float* num = ws + 3 * kChunk;
  float* den = ws + 4 * kChunk;
  const int n = mc.n;
  // Pass 1, shortest to longest: which frames are used, and R^ from the longest used one.
  for (int k = 0; k < n; ++k) {
    const FrameConst& c = mc.fc[k];
    const uint16_t* dn = dn_rows[k];
    float* used = ws + static_cast<size_t>(5 + k) * kChunk;
    const float off = c.offset, sat = c.sat_dn, pred = c.pred_limit, e_per_us = c.e_per_us;
    if (k == 0) {
      for (int x = 0; x < len; ++x) {
        const float v = static_cast<float>(dn[x]);
        const float s = v - off;
        const float u = static_cast<float>(v < sat);
        used[x] = u;
        prev[x] = u * s + (1.0f - u) * 1e30f;  // an unused frame predicts "saturated" for the next
        rhat[x] = u * s * e_per_us;
        best[x] = u * s;
      }
    } else {
      for (int x = 0; x < len; ++x) {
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
  // Pass 2: the weighted mean's sums with the shared estimate R^, group by group.
  for (int x = 0; x < len; ++x) rhat[x] = std::max(rhat[x], 0.0f);
  for (int k0 = 0; k0 < n; k0 += kGroup) {
    switch (std::min(kGroup, n - k0)) {
      case 1: group_pass<1>(mc, k0, dn_rows, len, ws, num, den); break;
      case 2: group_pass<2>(mc, k0, dn_rows, len, ws, num, den); break;
      case 3: group_pass<3>(mc, k0, dn_rows, len, ws, num, den); break;
      default: group_pass<kGroup>(mc, k0, dn_rows, len, ws, num, den); break;
    }
  }
  // Pass 3: radiance (e-/s at the optical centre, flat-fielded), then flags.
  const float sat_lower_bound = mc.sat_lower_bound;
  for (int x = 0; x < len; ++x) out[x] = radiance_of(num[x], den[x], mc.e_per_s_per_dn, sat_lower_bound);
  if (inv_resp)
    for (int x = 0; x < len; ++x) out[x] *= inv_resp[x];
  RowCounts rc;
  static_assert(kPixelSaturated == 1 && kPixelDark == 2);
  const float dark_limit = mc.dark_limit_dn;
  for (int x = 0; x < len; ++x) {
    const int sat = den[x] <= 0.0f;
    const int dark = (1 - sat) & static_cast<int>(best[x] < dark_limit);
    fl[x] = static_cast<uint8_t>(sat + 2 * dark);
    rc.saturated += sat;
    rc.dark += dark;
  }
  return rc;
}

// The same arithmetic as merge_chunk, in the same order per pixel, for a bracket of exactly
// N frames: pixel-outer and frame-inner, so that each frame's DN is read and converted once
// and the per-frame terms stay in registers instead of passing through the work buffers.
template <int N, bool Flat>
STA_SIMD_INLINE RowCounts merge_chunk_n(const MergeConst& mc, const uint16_t* const* dn_rows, int len,
                                        const float* inv_resp, float* out, uint8_t* fl) {
  const uint16_t* dn[N];
  float off[N], sat[N], pred[N], e_per_us[N];
  FrameConst fc[N];  // local copies: the byte stores to fl could alias mc.fc's floats
  for (int k = 0; k < N; ++k) {
    fc[k] = mc.fc[k];
    dn[k] = dn_rows[k];
    off[k] = mc.fc[k].offset;
    sat[k] = mc.fc[k].sat_dn;
    pred[k] = mc.fc[k].pred_limit;
    e_per_us[k] = mc.fc[k].e_per_us;
  }
  const float e_per_s = mc.e_per_s_per_dn, sat_lower_bound = mc.sat_lower_bound, dark_limit = mc.dark_limit_dn;
  int n_sat = 0, n_dark = 0;
  // The frames' rows, the flat row and the outputs are distinct arrays.
#pragma GCC ivdep
  for (int x = 0; x < len; ++x) {
    float s[N];
    bool used[N];
    const float v0 = static_cast<float>(dn[0][x]);
    s[0] = v0 - off[0];
    used[0] = v0 < sat[0];
    float prev = used[0] ? s[0] : 1e30f;
    float rhat = used[0] ? s[0] * e_per_us[0] : 0.0f;
    float best = used[0] ? s[0] : 0.0f;
#pragma GCC unroll 8
    for (int k = 1; k < N; ++k) {
      const float v = static_cast<float>(dn[k][x]);
      s[k] = v - off[k];
      const bool u = (prev < pred[k]) & (v < sat[k]);
      used[k] = u;
      prev = u ? s[k] : 1e30f;
      rhat = u ? s[k] * e_per_us[k] : rhat;
      best = u ? s[k] : best;
    }
    float num, den;
    rhat = std::max(rhat, 0.0f);
    weighted_sums<N>(fc, rhat, used, s, num, den);
    float r = radiance_of(num, den, e_per_s, sat_lower_bound);
    if constexpr (Flat) r *= inv_resp[x];
    out[x] = r;
    const int is_sat = den <= 0.0f;
    const int dark = (1 - is_sat) & static_cast<int>(best < dark_limit);
    fl[x] = static_cast<uint8_t>(is_sat + 2 * dark);
    n_sat += is_sat;
    n_dark += dark;
  }
  return {n_sat, n_dark};
}

template <int N>
STA_SIMD_INLINE RowCounts merge_chunk_n(const MergeConst& mc, const uint16_t* const* dn_rows, int len,
                                        const float* inv_resp, float* out, uint8_t* fl) {
  return inv_resp ? merge_chunk_n<N, true>(mc, dn_rows, len, inv_resp, out, fl)
                  : merge_chunk_n<N, false>(mc, dn_rows, len, inv_resp, out, fl);
}

// The chunk with the loop for the bracket's frame count, or the general one.
STA_SIMD_INLINE RowCounts merge_any_chunk(const MergeConst& mc, bool fixed, const uint16_t* const* dn_rows, int len,
                                          const float* inv_resp, float* out, uint8_t* fl, float* ws) {
  if (fixed) switch (mc.n) {
      case 1: return merge_chunk_n<1>(mc, dn_rows, len, inv_resp, out, fl);
      case 2: return merge_chunk_n<2>(mc, dn_rows, len, inv_resp, out, fl);
      case 3: return merge_chunk_n<3>(mc, dn_rows, len, inv_resp, out, fl);
      case 4: return merge_chunk_n<4>(mc, dn_rows, len, inv_resp, out, fl);
      case 5: return merge_chunk_n<5>(mc, dn_rows, len, inv_resp, out, fl);
      case 6: return merge_chunk_n<6>(mc, dn_rows, len, inv_resp, out, fl);
      case 7: return merge_chunk_n<7>(mc, dn_rows, len, inv_resp, out, fl);
      case 8: return merge_chunk_n<8>(mc, dn_rows, len, inv_resp, out, fl);
      default: break;
    }
  return merge_chunk(mc, dn_rows, len, inv_resp, out, fl, ws);
}

// The constants of a bracket of N frames for the vector kernels (merge_kernel.inc), in the
// order of increasing exposure.
template <int N>
struct MergeKernelConst {
  float off[N], sat[N], pred[N], e_per_us[N], t[N], c[N];
  float e_per_s_per_dn, sat_lower_bound, dark_limit, floor;
};

template <int N>
MergeKernelConst<N> kernel_const(const MergeConst& mc, float floor) {
  MergeKernelConst<N> kc;
  for (int k = 0; k < N; ++k) {
    const FrameConst& c = mc.fc[k];
    kc.off[k] = c.offset;
    kc.sat[k] = c.sat_dn;
    kc.pred[k] = c.pred_limit;
    kc.e_per_us[k] = c.e_per_us;
    kc.t[k] = c.t;
    kc.c[k] = c.c;
  }
  kc.e_per_s_per_dn = mc.e_per_s_per_dn;
  kc.sat_lower_bound = mc.sat_lower_bound;
  kc.dark_limit = mc.dark_limit_dn;
  kc.floor = floor;
  return kc;
}

#if STA_SIMD_X86
// The vector operations of merge_kernel.inc for AVX2: 8 lanes, masks as all-ones lanes.
#pragma GCC push_options
#pragma GCC target("avx2")
namespace avx2 {
struct Ops {
  static constexpr int W = 8;
  using F = __m256;
  using M = __m256;
  using I = __m256i;
  static F set1(float v) { return _mm256_set1_ps(v); }
  static F load(const float* p) { return _mm256_loadu_ps(p); }
  static F load_u16(const uint16_t* p) {
    return _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p))));
  }
  static void store(float* p, F v) { _mm256_storeu_ps(p, v); }
  static void stream(float* p, F v) { _mm256_stream_ps(p, v); }
  static F add(F a, F b) { return _mm256_add_ps(a, b); }
  static F sub(F a, F b) { return _mm256_sub_ps(a, b); }
  static F mul(F a, F b) { return _mm256_mul_ps(a, b); }
  static F div(F a, F b) { return _mm256_div_ps(a, b); }
  static F max(F a, F b) { return _mm256_max_ps(a, b); }  // a > b ? a : b
  static M lt(F a, F b) { return _mm256_cmp_ps(a, b, _CMP_LT_OQ); }
  static M le(F a, F b) { return _mm256_cmp_ps(a, b, _CMP_LE_OQ); }
  static M gt(F a, F b) { return _mm256_cmp_ps(a, b, _CMP_GT_OQ); }
  static M both(M a, M b) { return _mm256_and_ps(a, b); }
  static M and_not(M a, M b) { return _mm256_andnot_ps(a, b); }  // !a && b
  // m ? a : b for all-ones / all-zeros lanes m. Written as the instruction itself: GCC 12
  // folds _mm256_blendv_ps into "sign of m < 0 ? a : b" and, when m is an AND of compares,
  // re-derives the sign mask with a vpcmpgtd per blend chain (one per frame in the merge).
  static F select(M m, F a, F b) {
    F r;
    asm("vblendvps %3, %2, %1, %0" : "=x"(r) : "x"(b), "xm"(a), "x"(m));
    return r;
  }
  static F zero_unless(M m, F a) { return _mm256_and_ps(m, a); }
  // Pixels [0, n) of a row's flags (n a multiple of W): how many are saturated (1) and dark (2).
  static void count_flags(const uint8_t* p, int n, int& sat, int& dark) {
    int x = 0;
    for (; x + 32 <= n; x += 32) {
      const __m256i v = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p + x));
      sat += __builtin_popcount(static_cast<unsigned>(_mm256_movemask_epi8(_mm256_cmpeq_epi8(v, _mm256_set1_epi8(1)))));
      dark += __builtin_popcount(static_cast<unsigned>(_mm256_movemask_epi8(_mm256_cmpeq_epi8(v, _mm256_set1_epi8(2)))));
    }
    for (; x < n; ++x) sat += p[x] == 1, dark += p[x] == 2;
  }
  // is_sat + 2 dark per pixel, 8 bytes.
  static void store_flags(uint8_t* p, M sat, M dark) {
    const __m256i v = _mm256_or_si256(_mm256_and_si256(_mm256_castps_si256(sat), _mm256_set1_epi32(1)),
                                      _mm256_and_si256(_mm256_castps_si256(dark), _mm256_set1_epi32(2)));
    const __m128i w = _mm_packs_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(p), _mm_packus_epi16(w, w));
  }
  static I bits(F v) { return _mm256_castps_si256(v); }
  static F from_bits(I v) { return _mm256_castsi256_ps(v); }
  static I set1_i(int v) { return _mm256_set1_epi32(v); }
  static I sub_i(I a, I b) { return _mm256_sub_epi32(a, b); }
  static I and_i(I a, I b) { return _mm256_and_si256(a, b); }
  static I or_i(I a, I b) { return _mm256_or_si256(a, b); }
  static I shift_right_23(I a) { return _mm256_srli_epi32(a, 23); }
  static I decrement_where(M m, I e) { return _mm256_add_epi32(e, _mm256_castps_si256(m)); }
  static F to_float(I e) { return _mm256_cvtepi32_ps(e); }
};
#include "algorithms/preprocess/merge_kernel.inc"
}  // namespace avx2
#pragma GCC pop_options

// The same operations for AVX-512 (F, BW, VL, DQ): 16 lanes, masks in k registers.
#pragma GCC push_options
#pragma GCC target("avx2,avx512f,avx512bw,avx512vl,avx512dq")
namespace avx512 {
struct Ops {
  static constexpr int W = 16;
  using F = __m512;
  using M = __mmask16;
  using I = __m512i;
  static F set1(float v) { return _mm512_set1_ps(v); }
  static F load(const float* p) { return _mm512_loadu_ps(p); }
  static F load_u16(const uint16_t* p) {
    return _mm512_cvtepi32_ps(_mm512_cvtepu16_epi32(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p))));
  }
  static void store(float* p, F v) { _mm512_storeu_ps(p, v); }
  static void stream(float* p, F v) { _mm512_stream_ps(p, v); }
  static F add(F a, F b) { return _mm512_add_ps(a, b); }
  static F sub(F a, F b) { return _mm512_sub_ps(a, b); }
  static F mul(F a, F b) { return _mm512_mul_ps(a, b); }
  static F div(F a, F b) { return _mm512_div_ps(a, b); }
  static F max(F a, F b) { return _mm512_max_ps(a, b); }  // a > b ? a : b
  static M lt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ); }
  static M le(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_LE_OQ); }
  static M gt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }
  static M both(M a, M b) { return _kand_mask16(a, b); }
  static M and_not(M a, M b) { return _kandn_mask16(a, b); }  // !a && b
  static F select(M m, F a, F b) { return _mm512_mask_blend_ps(m, b, a); }
  static F zero_unless(M m, F a) { return _mm512_maskz_mov_ps(m, a); }
  static void count_flags(const uint8_t* p, int n, int& sat, int& dark) {
    int x = 0;
    for (; x + 64 <= n; x += 64) {
      const __m512i v = _mm512_loadu_si512(p + x);
      sat += __builtin_popcountll(_mm512_cmpeq_epi8_mask(v, _mm512_set1_epi8(1)));
      dark += __builtin_popcountll(_mm512_cmpeq_epi8_mask(v, _mm512_set1_epi8(2)));
    }
    for (; x < n; ++x) sat += p[x] == 1, dark += p[x] == 2;
  }
  static void store_flags(uint8_t* p, M sat, M dark) {
    const __m128i v = _mm_mask_mov_epi8(_mm_maskz_mov_epi8(sat, _mm_set1_epi8(1)), dark, _mm_set1_epi8(2));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(p), v);
  }
  static I bits(F v) { return _mm512_castps_si512(v); }
  static F from_bits(I v) { return _mm512_castsi512_ps(v); }
  static I set1_i(int v) { return _mm512_set1_epi32(v); }
  static I sub_i(I a, I b) { return _mm512_sub_epi32(a, b); }
  static I and_i(I a, I b) { return _mm512_and_si512(a, b); }
  static I or_i(I a, I b) { return _mm512_or_si512(a, b); }
  static I shift_right_23(I a) { return _mm512_srli_epi32(a, 23); }
  static I decrement_where(M m, I e) { return _mm512_mask_sub_epi32(e, m, e, _mm512_set1_epi32(1)); }
  static F to_float(I e) { return _mm512_cvtepi32_ps(e); }
};
#include "algorithms/preprocess/merge_kernel.inc"
}  // namespace avx512
#pragma GCC pop_options
#endif

// Finished rows out by streaming stores, 8 floats per store on the AVX2 path.
template <Isa L>
STA_SIMD_INLINE void stream_out(const float* src, float* dst, int n) {
  if constexpr (L != Isa::kBaseline)
    simd::stream_copy_avx2(src, dst, n);
  else
    simd::stream_copy(src, dst, n);
}

// The vector kernel's part of row y in the ISA L (AVX2 or AVX-512): returns the pixels it
// did (a multiple of its width) and adds its counts. One call per row, not inlined: a
// function without the target cannot inline one with it.
template <Isa L>
STA_SIMD_INLINE int kernel_row(const MergeConst& mc, float floor, const uint16_t* const* dn, const float* inv_resp, int w,
                               float* out, uint8_t* fl, float* lg, bool band_first, float* colsum, RowCounts& total) {
#if STA_SIMD_X86
  if constexpr (L == Isa::kAvx512)
    return avx512::merge_row(mc, floor, dn, inv_resp, w, out, fl, lg, band_first, colsum, total);
  else
    return avx2::merge_row(mc, floor, dn, inv_resp, w, out, fl, lg, band_first, colsum, total);
#else
  (void)mc, (void)floor, (void)dn, (void)inv_resp, (void)w, (void)out, (void)fl, (void)lg, (void)band_first, (void)colsum,
      (void)total;
  return 0;
#endif
}

// Rows [y0, y1) (whole bands of log->block rows when log is set), compiled for the x86-64
// baseline, AVX2 and AVX-512. With `log`, each chunk's radiance is logged and summed into the
// band's column sums while it is still in L1. On AVX2 and AVX-512 a row whose radiance and
// log rows are aligned for streaming stores goes through the vector kernel
// (merge_kernel.inc) up to a multiple of its width; the rest of the row, and every row
// otherwise, through the chunk loops.
template <Isa L>
STA_SIMD_INLINE RowCounts merge_rows_body(const MergeConst& mc, int y0, int y1, const FlatField* flat, cv::Mat& radiance,
                                          cv::Mat& flags, LogRadiance* log) {
  std::vector<float> ws(static_cast<size_t>(7 + mc.n) * kChunk);
  float* rad = ws.data() + static_cast<size_t>(5 + mc.n) * kChunk;  // the chunk's radiance
  float* lg = rad + kChunk;                                         // and its log
  std::vector<const uint16_t*> dn(static_cast<size_t>(mc.n));
  const int w = radiance.cols, h = radiance.rows;
  std::vector<float> colsum(log ? static_cast<size_t>(w) : 0);
  const float floor = log ? static_cast<float>(log->floor) : 0.0f;
  // The vector kernel: AVX2 or AVX-512, a bracket of 1 to 8 frames, the log asked for.
  const bool kernel = L != Isa::kBaseline && log && mc.fixed && mc.n >= 1 && mc.n <= 8;
  constexpr uintptr_t kStreamAlign = L == Isa::kAvx512 ? 64 : 32;
  // Without a flat field the kernel multiplies by ones: r * 1 is r, the same bits.
  std::vector<float> ones(kernel && !flat ? static_cast<size_t>(w) : 0, 1.0f);
  RowCounts total;
  for (int y = y0; y < y1; ++y) {
    const float* inv_resp = flat ? flat->inverse_response.ptr<float>(y) : nullptr;
    float* out = radiance.ptr<float>(y);
    uint8_t* fl = flags.ptr<uint8_t>(y);
    const bool band_start = log && y % log->block == 0;
    int x_start = 0;
    if constexpr (L != Isa::kBaseline) if (kernel) {
      float* lrow = log->log.ptr<float>(y);
      if ((reinterpret_cast<uintptr_t>(out) | reinterpret_cast<uintptr_t>(lrow)) % kStreamAlign == 0) {
        for (int k = 0; k < mc.n; ++k) dn[static_cast<size_t>(k)] = mc.fc[k].image->ptr<uint16_t>(y);
        x_start = kernel_row<L>(mc, floor, dn.data(), inv_resp ? inv_resp : ones.data(), w, out, fl, lrow,
                                    band_start, colsum.data(), total);
      }
    }
    for (int x0 = x_start; x0 < w; x0 += kChunk) {
      for (int k = 0; k < mc.n; ++k) dn[static_cast<size_t>(k)] = mc.fc[k].image->ptr<uint16_t>(y) + x0;
      const int len = std::min(kChunk, w - x0);
      // The chunk is finished in L1 and streamed out: radiance and log are written once and
      // not read back by this pass.
      const RowCounts rc =
          merge_any_chunk(mc, mc.fixed, dn.data(), len, inv_resp ? inv_resp + x0 : nullptr, rad, fl + x0, ws.data());
      total.saturated += rc.saturated;
      total.dark += rc.dark;
      stream_out<L>(rad, out + x0, len);
      if (log) {
        log_floor_span(rad, floor, len, lg);
        column_sum_span(lg, len, band_start, colsum.data() + x0);
        stream_out<L>(lg, log->log.ptr<float>(y) + x0, len);
      }
    }
    if (log && (y % log->block == log->block - 1 || y == h - 1)) {
      const int by = y / log->block;
      block_means_of_band(colsum.data(), w, log->block, y - by * log->block + 1, log->block_mean.ptr<float>(by));
    }
  }
  simd::stream_fence();  // the streamed rows are visible before the pool's join
  return total;
}

RowCounts merge_rows_sse2(const MergeConst& mc, int y0, int y1, const FlatField* flat, cv::Mat& radiance, cv::Mat& flags,
                          LogRadiance* log) {
  return merge_rows_body<Isa::kBaseline>(mc, y0, y1, flat, radiance, flags, log);
}
STA_TARGET_AVX2 RowCounts merge_rows_avx2(const MergeConst& mc, int y0, int y1, const FlatField* flat, cv::Mat& radiance,
                                          cv::Mat& flags, LogRadiance* log) {
  return merge_rows_body<Isa::kAvx2>(mc, y0, y1, flat, radiance, flags, log);
}
STA_TARGET_AVX512 RowCounts merge_rows_avx512(const MergeConst& mc, int y0, int y1, const FlatField* flat,
                                              cv::Mat& radiance, cv::Mat& flags, LogRadiance* log) {
  return merge_rows_body<Isa::kAvx512>(mc, y0, y1, flat, radiance, flags, log);
}

}  // namespace

MergeStats HdrMerger::merge(std::span<const cv::Mat> frames, std::span<const double> exposures_us,
                            const FlatField* flat, cv::Mat& radiance, cv::Mat& flags, LogRadiance* log) {
  validate_bracket(frames, exposures_us);
  if (log && log->block < 1) throw PreprocessError("log radiance block must be >= 1 pixel");
  const cv::Size size = frames[0].size();
  if (flat && flat->inverse_response.size() != size)
    throw PreprocessError("flat-field map is " + size_text(flat->inverse_response.size()) + " but the frames are " +
                          size_text(size));
  const int n = static_cast<int>(frames.size());

  std::vector<int> order(static_cast<size_t>(n));
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return exposures_us[a] < exposures_us[b]; });

  std::vector<FrameConst> fc(static_cast<size_t>(n));  // n is a handful; one small allocation per call, not per pixel
  const double sat_dn = sensor_.saturation_dn();
  // sigma (group_sums): a power of two that puts the geometric mean of the smallest and the
  // largest e_k = R^ + var0_k / t_k this bracket can give at about 1, so that a group's
  // product of four stays within (largest / smallest)^+-2 of 1, far from float's limits for
  // any exposure range a camera has. Scaling by a power of two is exact.
  double c_min = 0.0, c_max = 0.0;
  for (int k = 0; k < n; ++k) {
    const double t = exposures_us[order[static_cast<size_t>(k)]];
    const double c = sensor_.signal_independent_variance_e2(t) / t;
    c_min = k == 0 ? c : std::min(c_min, c);
    c_max = k == 0 ? c : std::max(c_max, c);
  }
  const double t_shortest = exposures_us[order[0]];
  const double rhat_max = std::max(0.0, sat_dn - sensor_.offset_dn(t_shortest)) * sensor_.gain_e_per_dn / t_shortest;
  const double sigma = std::ldexp(1.0, static_cast<int>(std::lround(-0.5 * std::log2(c_min * (rhat_max + c_max)))));
  for (int k = 0; k < n; ++k) {
    const int i = order[static_cast<size_t>(k)];
    const double t = exposures_us[i];
    FrameConst& c = fc[static_cast<size_t>(k)];
    c.image = &frames[i];
    c.offset = static_cast<float>(sensor_.offset_dn(t));
    c.t = static_cast<float>(t);
    c.e_per_us = static_cast<float>(sigma * sensor_.gain_e_per_dn / t);
    c.c = static_cast<float>(sigma * sensor_.signal_independent_variance_e2(t) / t);
    c.sat_dn = static_cast<float>(sat_dn);
    const double clip_signal = sensor_.clip_dn - sensor_.offset_dn(t);
    c.pred_limit = k == 0 ? 0.0f
                          : static_cast<float>(options_.predicted_saturation_fraction * clip_signal *
                                               exposures_us[order[static_cast<size_t>(k - 1)]] / t);
  }
  MergeConst mc;
  mc.fc = fc.data();
  mc.n = n;
  mc.e_per_s_per_dn = static_cast<float>(sensor_.gain_e_per_dn * 1e6);
  mc.fixed = options_.fixed_count_loops;
  mc.dark_limit_dn =
      static_cast<float>(sensor_.signal_for_snr_dn(options_.dark_snr, exposures_us[order[static_cast<size_t>(n - 1)]]));
  const auto shortest_e_per_us = static_cast<float>(sensor_.gain_e_per_dn / t_shortest);
  mc.sat_lower_bound = static_cast<float>((sat_dn - fc[0].offset) * shortest_e_per_us * 1e6);

  radiance.create(size, CV_32F);
  flags.create(size, CV_8U);

  MergeStats stats;
  stats.pixels = static_cast<int64_t>(size.area());
  stats.radiance_floor_e_per_s =
      std::sqrt(sensor_.signal_independent_variance_e2(fc[static_cast<size_t>(n - 1)].t)) / fc[static_cast<size_t>(n - 1)].t * 1e6;

  if (log) {
    log->floor = stats.radiance_floor_e_per_s;
    log->log.create(size, CV_32F);
    log->block_mean.create((size.height + log->block - 1) / log->block, (size.width + log->block - 1) / log->block, CV_32F);
  }

  // Bands of rows over OpenCV's thread pool (cv::setNumThreads; one thread runs them in
  // turn). Pixels are independent, the counts integers and a band's block sums its own: any
  // split gives the same result.
  const Isa isa = simd::isa_up_to(options_.max_isa);
  const auto rows = isa == Isa::kAvx512 ? merge_rows_avx512 : isa == Isa::kAvx2 ? merge_rows_avx2 : merge_rows_sse2;
  const int band = log ? log->block : 1;
  const int bands = (size.height + band - 1) / band;
  std::atomic<int64_t> saturated{0}, dark{0};
  cv::parallel_for_(cv::Range(0, bands), [&](const cv::Range& r) {
    const RowCounts rc = rows(mc, r.start * band, std::min(size.height, r.end * band), flat, radiance, flags, log);
    saturated += rc.saturated;
    dark += rc.dark;
  }, std::max(1, size.height / kRowsPerStripe));
  stats.saturated_everywhere = saturated;
  stats.dark_everywhere = dark;
  if (stats.saturated_everywhere == stats.pixels)
    throw PreprocessError("all " + std::to_string(n) + " frames are saturated everywhere (shortest exposure " +
                          std::to_string(fc[0].t) + " us): nothing to merge");
  return stats;
}

}  // namespace sta::preprocess
